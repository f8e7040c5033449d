"""The contract: every Zenoh key expression and every message schema.

Payloads are msgpack maps. Every message carries ``v`` (the schema version)
and ``type`` (its name). Receivers call :func:`decode`, which raises
:class:`ContractError` on anything malformed, of the wrong type or version, or
holding a NaN/infinity; the receiver logs and counts it and changes nothing.

docs/contract.md describes the same contract for people writing a service
in another language. Keep the two in step.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal, TypeVar, Union

import msgpack
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, StringConstraints, ValidationError

SCHEMA_VERSION = 1


class Keys:
    """Key expressions, all under ``tl/<namespace>/``."""

    def __init__(self, namespace: str):
        if not namespace or any(c in namespace for c in "/*$?#"):
            raise ValueError(f"namespace {namespace!r} must be one non-empty key chunk")
        self.prefix = f"tl/{namespace}"

    # sim, one set per robot instance ("operator", "eval", ...)
    def sim_state(self, robot: str) -> str:  # pub: State
        return f"{self.prefix}/sim/{robot}/state"

    def sim_act(self, robot: str) -> str:  # queryable: ActRequest -> State | ErrorReply
        return f"{self.prefix}/sim/{robot}/act"

    def sim_reset(self, robot: str) -> str:  # queryable: ResetRequest -> State | ErrorReply
        return f"{self.prefix}/sim/{robot}/reset"

    def sim_snapshot(self, robot: str) -> str:  # queryable: SnapshotRequest -> State
        return f"{self.prefix}/sim/{robot}/snapshot"

    def sim_render(self, robot: str) -> str:  # queryable: RenderRequest -> RenderReply | ErrorReply
        return f"{self.prefix}/sim/{robot}/render"

    def sim_halt(self, robot: str) -> str:  # queryable: HaltRequest -> State (the action in progress stops soon)
        return f"{self.prefix}/sim/{robot}/halt"

    # arbiter
    @property
    def arbiter_cmd(self) -> str:  # queryable: OperatorCommand -> CommandReply
        return f"{self.prefix}/arbiter/cmd"

    @property
    def arbiter_control(self) -> str:  # queryable: ControlRequest -> ControlReply
        return f"{self.prefix}/arbiter/control"

    @property
    def arbiter_history(self) -> str:  # queryable: HistoryQuery -> HistoryReply
        return f"{self.prefix}/arbiter/history"

    @property
    def arbiter_events(self) -> str:  # pub: EpisodeStart | Turn | Proposal | Accepted | StepDone | EpisodeEnd
        # | Evaluation | StatusEvent
        return f"{self.prefix}/arbiter/events"

    # learner
    @property
    def learner_ingest(self) -> str:  # queryable: IngestRequest -> IngestReply
        return f"{self.prefix}/learner/ingest"

    @property
    def learner_weights(self) -> str:  # pub: Weights; queryable: WeightsQuery -> Weights | ErrorReply
        return f"{self.prefix}/learner/weights"

    @property
    def learner_policy(self) -> str:  # queryable: PolicyQuery -> PolicyReply
        return f"{self.prefix}/learner/policy"

    @property
    def learner_status(self) -> str:  # pub: LearnerStatus (on change); queryable: LearnerStatusQuery -> LearnerStatus
        return f"{self.prefix}/learner/status"

    # liveliness tokens
    def alive(self, service: str, instance: str) -> str:
        return f"{self.prefix}/alive/{service}/{instance}"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/**"


class ContractError(ValueError):
    """A message that does not follow the contract."""


# ---- limits ----------------------------------------------------------------
# One place for every bound a message is checked against. Tags and ids are capped in UTF-8 bytes.

WORLD_XY_M = 100.0  # |x|, |y| of any pose or ball, world frame
MOVE_XY_M = 1.0  # |x|, |y| of one moveTo, robot frame
MAX_ACTIONS = 64  # action indices are < this; the task's own count is checked where the task is known
MAX_STEPS = 1_000_000  # a step index, an episode's length
MAX_COUNT = 2**53  # counters and sequence numbers (exact in a float64, fit SQLite's INTEGER)
MAX_VERSION = 2**31 - 1  # a weights / policy version
MAX_VERSION_JUMP = 1000  # a version more than this past the last one adopted is implausible (check_version)
MAX_ABS = 1e12  # costs, Q-values, scales, times (a wall-clock epoch too): finite and within this
TAG_BYTES = 128  # an action's tag
ID_BYTES = 128  # run, episode and robot ids, names of things
NAME_BYTES = 256  # an operator's display name
TEXT_BYTES = 2048  # reasons and error texts
MAX_STATES = 20_000  # states in one policy query or reply (the page's policy map: up to 100 x 180)
MAX_ITEMS = 4096  # items in one ingest batch, acks and rejections in its reply
MAX_TRIALS = 64  # trials in one evaluation
MAX_STARTS = 4096  # a trial's start: its index in the test spots or in a set of random starts
MAX_PATH = 1000  # poses in one trial's path
MAX_ROWS = 100_000  # rows in one history reply (HistoryQuery.limit's bound)
MAX_LAYERS = 16
MAX_WIDTH = 4096  # units in one layer
MAX_WEIGHTS_BYTES = 64 * 2**20
MAX_IMAGE_BYTES = 16 * 2**20
MAX_PAYLOAD_BYTES = 80 * 2**20  # the largest message of any type (Message.MAX_BYTES is each type's)


def _fits(limit: int):
    def check(s: str) -> str:
        if len(s.encode("utf-8", "surrogatepass")) > limit:
            raise ValueError(f"longer than {limit} bytes")
        return s
    return AfterValidator(check)


def _text(limit: int):
    # max_length (characters) refuses a huge string before it is encoded; a character is at most 4 bytes
    return Annotated[str, StringConstraints(max_length=limit), _fits(limit)]


def fixed(*items):
    # msgpack arrays arrive as lists: a fixed-size tuple takes a list, its items stay strict
    return Annotated[tuple[items], Strict(False)]


Tag = _text(TAG_BYTES)
Id = _text(ID_BYTES)
Name = _text(NAME_BYTES)
Text = _text(TEXT_BYTES)
Int = Annotated[int, Field(ge=-MAX_COUNT, le=MAX_COUNT)]
Count = Annotated[int, Field(ge=0, le=MAX_COUNT)]
Step = Annotated[int, Field(ge=0, le=MAX_STEPS)]
Version = Annotated[int, Field(ge=0, le=MAX_VERSION)]
ActionIndex = Annotated[int, Field(ge=0, lt=MAX_ACTIONS)]
Float = Annotated[float, Field(ge=-MAX_ABS, le=MAX_ABS)]  # finite (Message forbids NaN/inf) and bounded
NonNegative = Annotated[float, Field(ge=0.0, le=MAX_ABS)]
Unit = Annotated[float, Field(ge=0.0, le=1.0)]  # a share, a rate, a probability
Feature = Unit  # a task feature
Coord = Annotated[float, Field(ge=-WORLD_XY_M, le=WORLD_XY_M)]
Angle = Annotated[float, Field(ge=-math.pi, le=math.pi)]
Distance = Annotated[float, Field(ge=0.0, le=3 * WORLD_XY_M)]
MoveXY = Annotated[float, Field(ge=-MOVE_XY_M, le=MOVE_XY_M)]
Pose = fixed(Coord, Coord, Angle)  # x, y (m), heading theta (rad, [-pi, pi]), world frame
Point = fixed(Coord, Coord)  # a world position (the ball)
Features = fixed(Feature, Feature)  # the task's state, each in [0, 1]
Move = fixed(MoveXY, MoveXY, Angle)  # moveTo(x, y, theta) in the robot frame
Decider = Literal["operator", "agent", "override"]
Fidelity = Literal["kinematic", "dynamic"]  # the sim's: a fitted motion model | MuJoCo physics
Recovery = Literal["", "reset_in_place", "get_up"]  # how the last fall was recovered ("": no fall)
ScheduleMode = Literal["gated", "ramp", "operator", "agent", "confidence"]
ErrorCode = Literal["invalid", "not_found", "conflict", "busy", "unavailable", "internal"]
# why the arbiter refused an operator's command (CommandReply.code)
RefusalCode = Literal["no_episode", "paused", "no_sim", "wrong_episode", "walking", "wrong_step", "unknown_action",
                      "not_open"]


def capped(item, n: int):
    """A list of at most ``n`` items."""
    return Annotated[list[item], Field(max_length=n)]


Row = dict[Id, Any]  # a history row: a store's columns by name (see docs/contract.md, history)


class Model(BaseModel):
    """Strict: no coercion between int, float, bool, str and bytes (an int is a valid float)."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, strict=True)


class Message(Model):
    TYPE: ClassVar[str] = ""
    MAX_BYTES: ClassVar[int] = 64 * 2**10  # a payload of this type is never larger: refused before unpacking
    v: Literal[1] = SCHEMA_VERSION


def max_bytes(*expected: type[Message]) -> int:
    """The largest payload a receiver expecting these types can get (any type: MAX_PAYLOAD_BYTES)."""
    return max(t.MAX_BYTES for t in expected) if expected else MAX_PAYLOAD_BYTES


def check_version(new: int, last: int | None) -> str:
    """Why a weights / policy ``new`` version must not be adopted after ``last`` ("" when it may).

    A learner's version grows by one per training cycle, so a receiver that has adopted ``last``
    refuses anything not newer and anything more than MAX_VERSION_JUMP past it: one forged
    version 2**31 - 1 cannot pin a receiver. The first version a receiver sees (``last`` None)
    is taken as it is.
    """
    if last is None:
        return ""
    if new <= last:
        return f"version {new} is not newer than {last}"
    if new > last + MAX_VERSION_JUMP:
        return f"version {new} jumps more than {MAX_VERSION_JUMP} past {last}"
    return ""


# ---- sim -------------------------------------------------------------------

class State(Message):
    TYPE: ClassVar[str] = "state"
    type: Literal["state"] = "state"
    robot: Id
    seq: Count  # increases with every state this robot instance publishes
    t: NonNegative  # sim time, seconds
    pose: Pose
    ball: Point
    distance: Distance  # m, robot centre to ball
    angle: Angle  # rad, signed, heading to the ball line, left positive
    fallen: bool = False
    falls: Count = 0  # falls counted since the sim started
    recovered: Recovery = ""  # how the last fall was recovered
    getting_up: bool = False  # the robot is getting up after a fall (display-rate states during the action)
    walking: bool = False  # True on display-rate states sent while an action runs
    fidelity: Fidelity
    physics: bool  # False for kinematic: not physics, a motion model
    duration: NonNegative = 0.0  # sim seconds the last action took
    tag: Tag = ""  # the caller's tag of the last action executed (lets a restarted caller tell if it ran)
    world: Id = ""  # this robot's world: new each time the sim starts (a change means the world was replaced)
    halted: bool = False  # the last action was stopped by a halt request before it finished


class ActRequest(Message):
    TYPE: ClassVar[str] = "act"
    type: Literal["act"] = "act"
    move: Move
    action: Annotated[int, Field(ge=-1, lt=MAX_ACTIONS)] = -1  # the task's action index, for the sim's log only
    tag: Tag = ""  # caller's id for this action (e.g. "<episode_id>/<step>"), logged by the sim


class ResetRequest(Message):
    TYPE: ClassVar[str] = "reset"
    type: Literal["reset"] = "reset"
    pose: Pose | None = None  # None: random start from the task's distribution
    ball: Point | None = None
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] | None = None


class HaltRequest(Message):
    """Stop the action in progress as soon as it is safe (the walk finishes its footstep and stands)."""

    TYPE: ClassVar[str] = "halt"
    type: Literal["halt"] = "halt"


class SnapshotRequest(Message):
    TYPE: ClassVar[str] = "snapshot"
    type: Literal["snapshot"] = "snapshot"


class ErrorReply(Message):
    """``code`` says what kind of failure it is (the gateway maps it to an HTTP status); ``error`` says why."""

    TYPE: ClassVar[str] = "error"
    type: Literal["error"] = "error"
    error: Text
    code: ErrorCode = "internal"


def error(code: ErrorCode, text: str) -> ErrorReply:
    """An ErrorReply whose text is cut to fit the contract (an error must never fail to be sent)."""
    raw = text.encode("utf-8", "replace")
    if len(raw) > TEXT_BYTES:
        text = raw[: TEXT_BYTES - 3].decode("utf-8", "ignore") + "..."
    return ErrorReply(error=text, code=code)


# ---- operator commands -----------------------------------------------------

class OperatorCommand(Message):
    TYPE: ClassVar[str] = "command"
    type: Literal["command"] = "command"
    robot: Id = "operator"  # which robot's step (a fleet has several; one robot: "operator")
    episode_id: Id
    step: Step
    action: ActionIndex
    operator: Name = "operator"


class CommandReply(Message):
    TYPE: ClassVar[str] = "command_reply"
    type: Literal["command_reply"] = "command_reply"
    accepted: bool
    reason: Text = ""
    code: RefusalCode | Literal[""] = ""  # why it was refused ("" when accepted)
    episode_id: Id = ""
    step: Annotated[int, Field(ge=-1, le=MAX_STEPS)] = -1
    decided_by: Literal["", "operator", "override"] = ""  # "operator" or "override" when accepted


# ---- arbiter control and history -------------------------------------------

class Schedule(Model):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
    mode: ScheduleMode
    ramp_episodes: Annotated[int, Field(ge=1, le=MAX_STEPS)] = 15
    agent_share: Unit | None = None  # current share (read only for gated)


class ControlRequest(Message):
    TYPE: ClassVar[str] = "control"
    type: Literal["control"] = "control"
    # start: start (or go on with) the run; new_run: end the current run and start another;
    # stop: pause and halt the robot as soon as it is safe; reset: end the episode (truncated), start the next
    op: Literal["status", "start", "new_run", "pause", "resume", "stop", "reset", "get_schedule", "set_schedule"]
    schedule: Schedule | None = None
    robot: Id | None = None  # status and reset are about one robot (None: the first); the rest, the whole run


class EvaluationSummary(Model):
    episode: Count
    avg_cost: NonNegative
    success_rate: Unit
    weights_version: Version


class Status(Model):
    """The arbiter's state, as ``control`` replies and ``status`` events carry it."""

    robot: Id = "operator"  # the robot the episode fields are about
    robots: capped(Id, 64) = Field(default_factory=lambda: ["operator"])  # every robot this arbiter runs
    run_id: Id | None = None
    profile: Id = ""  # the profile the run was started with
    running: bool = False
    paused: bool = False  # by a person (pause, stop); resume clears it
    hold: Text = ""  # why no step may start now ("" when one may): paused, no run, no operator (deadman)
    finished: bool = False
    episodes_done: Count = 0
    episode_id: Id | None = None
    episode: Count | None = None
    step: Step | None = None
    who: Literal["operator", "agent"] | None = None  # whose decision the open step awaits; None: none open
    walking: bool = False  # a decision is committed and the robot carries it out
    last_decided_by: Literal["", "operator", "agent", "override"] = ""
    mti: Unit = 0.0
    agent_share: Unit = 0.0
    schedule: Schedule | None = None
    weights_version: Version = 0
    last_evaluation: EvaluationSummary | None = None
    evaluating: bool = False
    outbox_pending: Count = 0
    services_up: capped(Id, 64) = Field(default_factory=list)
    rejected_messages: Annotated[dict[Text, Count], Field(max_length=256)] = Field(default_factory=dict)
    state: State | None = None


class ControlReply(Message):
    TYPE: ClassVar[str] = "control_reply"
    MAX_BYTES: ClassVar[int] = 2**20
    type: Literal["control_reply"] = "control_reply"
    ok: bool
    error: Text = ""
    code: ErrorCode | None = None  # set when not ok
    status: Status = Field(default_factory=Status)
    schedule: Schedule | None = None


class HistoryQuery(Message):
    TYPE: ClassVar[str] = "history"
    type: Literal["history"] = "history"
    what: Literal["runs", "episodes", "evaluations", "steps"]
    run_id: Id | None = None  # None: the current run
    episode_id: Id | None = None  # for "steps"
    limit: Annotated[int, Field(ge=1, le=MAX_ROWS)] = 1000


class HistoryReply(Message):
    TYPE: ClassVar[str] = "history_reply"
    MAX_BYTES: ClassVar[int] = MAX_PAYLOAD_BYTES
    type: Literal["history_reply"] = "history_reply"
    ok: bool
    error: Text = ""
    code: ErrorCode | None = None  # set when not ok: not_found (no such run), invalid (a malformed query)
    rows: capped(Row, MAX_ROWS) = Field(default_factory=list)


# ---- arbiter events (pub) --------------------------------------------------

class EpisodeStart(Message):
    TYPE: ClassVar[str] = "episode_start"
    type: Literal["episode_start"] = "episode_start"
    robot: Id = "operator"
    run_id: Id
    episode_id: Id
    episode: Count  # 1-based index within the run
    agent_share: Unit  # probability the agent decides a step this episode
    state: State


class Turn(Message):
    """Whose decision the next step is; sent before every step."""

    TYPE: ClassVar[str] = "turn"
    type: Literal["turn"] = "turn"
    robot: Id = "operator"
    run_id: Id
    episode_id: Id
    episode: Count
    step: Step
    who: Literal["operator", "agent"]
    state: State  # the state this step's decision is made on


class Proposal(Message):
    """The agent's intended action, published before it is executed."""

    TYPE: ClassVar[str] = "proposal"
    type: Literal["proposal"] = "proposal"
    robot: Id = "operator"
    run_id: Id
    episode_id: Id
    episode: Count
    step: Step
    action: ActionIndex
    q: capped(Float, MAX_ACTIONS)
    confidence: capped(Unit, MAX_ACTIONS) | None = None  # per action, in [0, 1], when the learner gives one
    deadline_s: NonNegative  # an operator command within this time overrides it


class Accepted(Message):
    """A decision was committed (durably) for a step: the robot walks it out next."""

    TYPE: ClassVar[str] = "accepted"
    type: Literal["accepted"] = "accepted"
    robot: Id = "operator"
    run_id: Id
    episode_id: Id
    episode: Count
    step: Step
    action: ActionIndex
    decided_by: Decider


class StatusEvent(Message):
    """Published whenever the run's control state changes (pause, stop, schedule, run)."""

    TYPE: ClassVar[str] = "status"
    MAX_BYTES: ClassVar[int] = 2**20
    type: Literal["status"] = "status"
    status: Status
    change: Text = ""  # what changed, for people: "paused", "schedule operator from this step", ...


class StepDone(Message):
    TYPE: ClassVar[str] = "step"
    type: Literal["step"] = "step"
    robot: Id = "operator"
    run_id: Id
    episode_id: Id
    episode: Count
    step: Step
    action: ActionIndex
    decided_by: Decider
    cost: Float
    terminal: bool
    truncated: bool
    state: State
    mti: Unit  # share of this episode's decisions made by the agent so far


class EpisodeEnd(Message):
    """Both an event and an ingest record: the learner trains only on complete episodes."""

    TYPE: ClassVar[str] = "episode_end"
    type: Literal["episode_end"] = "episode_end"
    robot: Id = "operator"
    run_id: Id
    episode_id: Id
    episode: Count
    steps: Step  # how many transitions the episode has
    reached_goal: bool
    cost: Float
    mti: Unit
    operator_steps: Step
    agent_steps: Step
    override_steps: Step
    # ended early because its world went away (the sim restarted) or the robot was halted:
    # its transitions are real, but it did not reach the goal or the step limit
    interrupted: bool = False


class Trial(Model):
    spot: Annotated[int, Field(ge=0, lt=MAX_STARTS)]
    start_pose: Pose
    ball: Point
    cost: NonNegative
    steps: Step
    success: bool
    path: capped(Pose, MAX_PATH) = Field(default_factory=list)


class Evaluation(Message):
    TYPE: ClassVar[str] = "evaluation"
    MAX_BYTES: ClassVar[int] = 4 * 2**20
    type: Literal["evaluation"] = "evaluation"
    robot: Id = "operator"  # whose episodes; the trials ran on that robot's eval robot
    run_id: Id
    episode: Count  # evaluated after this episode
    episodes: capped(Count, MAX_ITEMS) = Field(default_factory=list)  # every episode this evaluation stands for
    weights_version: Version  # the one policy version every trial used
    avg_cost: NonNegative
    success_rate: Unit
    trials: capped(Trial, MAX_TRIALS)


# ---- learner ---------------------------------------------------------------

class Transition(Message):
    TYPE: ClassVar[str] = "transition"
    type: Literal["transition"] = "transition"
    run_id: Id
    episode_id: Id
    step: Step
    s: Features  # task features in [0, 1]
    a: ActionIndex  # < the task's action count: the learner checks (ingest refuses what it cannot train on)
    s2: Features
    cost: Float
    terminal: bool  # reached S+; truncation is not terminal
    decided_by: Decider
    pose: Pose
    pose2: Pose

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.run_id, self.episode_id, self.step)


class IngestRequest(Message):
    TYPE: ClassVar[str] = "ingest"
    MAX_BYTES: ClassVar[int] = 4 * 2**20
    type: Literal["ingest"] = "ingest"
    items: capped(Annotated[Union[Transition, EpisodeEnd], Field(discriminator="type")], MAX_ITEMS)


class Rejection(Model):
    """An ingest item the learner will never store (it is not re-sent)."""

    index: Annotated[int, Field(ge=0, lt=MAX_ITEMS)]  # its position in IngestRequest.items
    reason: Text = ""


class IngestReply(Message):
    """``acked`` lists the positions in ``IngestRequest.items`` of the items now durable on the learner."""

    TYPE: ClassVar[str] = "ingest_reply"
    MAX_BYTES: ClassVar[int] = 4 * 2**20
    type: Literal["ingest_reply"] = "ingest_reply"
    acked: capped(Annotated[int, Field(ge=0, lt=MAX_ITEMS)], MAX_ITEMS)
    rejected: capped(Rejection, MAX_ITEMS) = Field(default_factory=list)


class Weights(Message):
    """A self-describing MLP: any learner that produces one can replace ours.

    ``data`` is little-endian float64, layer after layer; each layer is its
    weight matrix (n_out x n_in, row-major) then its biases (n_out).
    Q(s, a) = output_scale * net([features(s), one_hot(a)]). An ensemble sends
    ``members`` such networks (same layers) back to back in ``data``; its Q is
    their mean.
    """

    TYPE: ClassVar[str] = "weights"
    MAX_BYTES: ClassVar[int] = MAX_WEIGHTS_BYTES + 2**20
    type: Literal["weights"] = "weights"
    version: Version
    layers: Annotated[list[Annotated[int, Field(ge=1, le=MAX_WIDTH)]], Field(min_length=2, max_length=MAX_LAYERS)]
    activations: capped(Literal["sigmoid", "tanh", "linear", "relu"], MAX_LAYERS)  # one per non-input layer
    input_encoding: Literal["state2+onehot"] = "state2+onehot"
    n_actions: Annotated[int, Field(ge=1, le=MAX_ACTIONS)]
    output_scale: Float = 1.0
    members: Annotated[int, Field(ge=1, le=64)] = 1  # networks in data, back to back (an ensemble; Q is their mean)
    dtype: Literal["<f8"] = "<f8"
    data: Annotated[bytes, Field(max_length=MAX_WEIGHTS_BYTES)]
    trained_on: Count = 0  # transitions in the store when trained
    episodes: Count = 0
    learner: Id = "teleolearn.nfq"


class WeightsQuery(Message):
    TYPE: ClassVar[str] = "weights_query"
    type: Literal["weights_query"] = "weights_query"


class PolicyQuery(Message):
    TYPE: ClassVar[str] = "policy_query"
    MAX_BYTES: ClassVar[int] = 2**20
    type: Literal["policy_query"] = "policy_query"
    states: capped(Features, MAX_STATES)  # task features
    version: Version | None = None  # answer with this version (an evaluation pins one); None: the newest


class PolicyReply(Message):
    TYPE: ClassVar[str] = "policy_reply"
    MAX_BYTES: ClassVar[int] = 16 * 2**20
    type: Literal["policy_reply"] = "policy_reply"
    q: capped(capped(Float, MAX_ACTIONS), MAX_STATES)  # one cost per action, per state; the arbiter takes the arg-min
    version: Version = 0
    # per state, per action, in [0, 1]: how sure the learner is of that action (None: it cannot say)
    confidence: capped(capped(Unit, MAX_ACTIONS), MAX_STATES) | None = None


class LearnerStatusQuery(Message):
    TYPE: ClassVar[str] = "learner_status_query"
    type: Literal["learner_status_query"] = "learner_status_query"


class CycleStats(Model):
    """One training cycle's figures, as the learner that ran it reports them (the experiment's report plots them)."""

    version: Version  # the weights version the cycle published
    episodes: Count  # complete episodes trained on
    samples: Count = 0
    patterns: Count = 0  # training patterns (samples, hint-to-goal patterns, the operator's other actions)
    epochs: NonNegative | None = None  # RPROP epochs run (an ensemble's mean); None: not trained
    mse: NonNegative | None = None  # the final training error (an ensemble's mean); None: not trained
    target_max: Float | None = None  # the largest cost target
    weight_max: NonNegative | None = None  # the largest |weight|
    promoted: bool | None = None  # the promotion gate: the candidate acts; None: no gate this cycle
    gate_candidate: Unit | None = None  # the gate's success from fresh random starts: the candidate's
    gate_acting: Unit | None = None  # ... and the acting policy's


class LearnerStatus(Message):
    """How training goes: a cycle that fails is counted and described here, never only logged.

    ``training``: ``ok`` (the last cycle published weights), ``failing`` (the last cycle failed),
    ``idle`` (no cycle yet), ``off`` (``learner.train`` false).
    """

    TYPE: ClassVar[str] = "learner_status"
    type: Literal["learner_status"] = "learner_status"
    learner: Id = "teleolearn.nfq"
    training: Literal["ok", "failing", "idle", "off"]
    version: Version = 0  # the newest weights / policy version (0: none yet)
    transitions: Count = 0  # stored
    cycles: Count = 0  # training cycles that published weights (since this process started)
    failed_cycles: Count = 0  # since this process started
    consecutive_failures: Count = 0
    last_error: Text = ""  # the last failed cycle's exception, one line
    last_failure_t: NonNegative = 0.0  # wall-clock time of the last failure (0: none)
    rejected_items: Count = 0  # ingested items refused as untrainable (since this process started)
    last_cycle: CycleStats | None = None  # the newest cycle that published weights (since this process started)


class RenderRequest(Message):
    """A picture of one robot's world, rendered offscreen by the sim."""

    TYPE: ClassVar[str] = "render"
    type: Literal["render"] = "render"
    camera: Literal["top", "head", "follow"] = "top"  # top-down over robot and ball | NAO's head camera | follow view
    width: Annotated[int, Field(ge=16, le=1280)] = 320
    height: Annotated[int, Field(ge=16, le=960)] = 240
    live: bool = False  # a frame of a live view: no shadows or reflections (cheaper)


class RenderReply(Message):
    TYPE: ClassVar[str] = "render_reply"
    MAX_BYTES: ClassVar[int] = MAX_IMAGE_BYTES + 2**20
    type: Literal["render_reply"] = "render_reply"
    camera: Id
    width: Annotated[int, Field(ge=1, le=4096)]
    height: Annotated[int, Field(ge=1, le=4096)]
    format: Literal["png"] = "png"
    image: Annotated[bytes, Field(max_length=MAX_IMAGE_BYTES)]  # the PNG file
    t: NonNegative = 0.0  # sim time of the picture
    physics: bool = True  # False: the kinematic fidelity, drawn as a standing NAO put at its pose
    fidelity: Literal["", "kinematic", "dynamic"] = ""


_ALL = [
    State, ActRequest, ResetRequest, HaltRequest, SnapshotRequest, ErrorReply, OperatorCommand, CommandReply,
    ControlRequest, ControlReply, HistoryQuery, HistoryReply, EpisodeStart, Turn, Proposal, Accepted, StepDone,
    EpisodeEnd, Evaluation, StatusEvent, Transition, IngestRequest, IngestReply, Weights, WeightsQuery, PolicyQuery,
    PolicyReply, LearnerStatusQuery, LearnerStatus, RenderRequest, RenderReply,
]
BY_TYPE: dict[str, type[Message]] = {cls.TYPE: cls for cls in _ALL}

M = TypeVar("M", bound=Message)


def encode(msg: Message) -> bytes:
    return msgpack.packb(msg.model_dump(mode="python"), use_bin_type=True)


def _unpack(payload: bytes | bytearray | memoryview, limit: int = MAX_PAYLOAD_BYTES) -> dict:
    if len(payload) > limit:
        raise ContractError(f"payload of {len(payload)} bytes is over {limit}")
    try:
        obj = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several exception types
        raise ContractError(f"not msgpack: {type(e).__name__} {e}"[:200]) from None
    if not isinstance(obj, dict):
        raise ContractError(f"expected a msgpack map, got {type(obj).__name__}")
    v = obj.get("v")
    if type(v) is not int or v != SCHEMA_VERSION:  # True == 1 in Python
        raise ContractError(f"schema version {v!r:.40} is not {SCHEMA_VERSION}")
    return obj


def decode(payload: bytes | bytearray | memoryview, *expected: type[M]) -> M:
    """Decode and validate; ``expected`` limits which message types are accepted (and how large)."""
    obj = _unpack(payload, max_bytes(*expected))
    kind = obj.get("type")
    cls = BY_TYPE.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ContractError(f"unknown message type {kind!r:.60}")
    if expected and cls not in expected:
        raise ContractError(f"expected {', '.join(e.TYPE for e in expected)}, got {kind!r}")
    try:
        return cls.model_validate(obj)
    except ValidationError as e:
        raise ContractError(f"invalid {kind}: {describe(e)}") from None


def describe(e: ValidationError) -> str:
    """The first problem of a validation error, one short line (never echoing a large input)."""
    first = e.errors(include_url=False, include_input=False)[0]
    where = ".".join(str(p)[:40] for p in first.get("loc", ()))
    return f"{where}: {first.get('msg', '')[:200]}"
