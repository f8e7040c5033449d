"""Teach a real stack with the scripted expert and check its learner's store against the sim's action log."""

from __future__ import annotations

import sqlite3

from support.stack import Stack
from support.waiting import wait_progressing


def learner_rows(stack: Stack) -> list[tuple]:
    db = sqlite3.connect(stack.data_dir / "learner.sqlite")
    try:
        return db.execute("SELECT run_id, episode_id, step, a, decided_by FROM transitions").fetchall()
    finally:
        db.close()


def executed_and_stored(stack: Stack) -> tuple[dict, dict, int]:
    executed = {}
    for entry in stack.sim_log("operator"):
        ep, step = entry["tag"].rsplit("/", 1)
        key = (ep, int(step))
        assert key not in executed, f"the sim executed {key} twice"
        executed[key] = entry["action"]
    rows = learner_rows(stack)
    return executed, {(r[1], r[2]): r[3] for r in rows}, len(rows)


def assert_store_matches_sim_log(stack: Stack) -> int:
    """Exactly the transitions the sim executed: same (episode, step, action), no duplicates.

    A step that was walking when the run was paused is recorded a moment after the sim logs it,
    so this waits (bounded) for the store to catch up; a lost transition still fails it.
    """
    try:
        stack.wait(lambda: (lambda e, s, n: e == s)(*executed_and_stored(stack)), 20, "the store to catch up")
    except TimeoutError:
        pass  # the assertions below show what differs
    executed, stored, n_rows = executed_and_stored(stack)
    assert len(stored) == n_rows, "duplicate transitions in the learner's store"
    missing = sorted(k for k in executed if k not in stored)
    extra = sorted(k for k in stored if k not in executed)
    changed = sorted(k for k in executed if k in stored and stored[k] != executed[k])
    assert not (missing or extra or changed), (
        f"{stack.data_dir.name}: executed, not stored {missing[:5]} ({len(missing)}); stored, not executed "
        f"{extra[:5]} ({len(extra)}); another action {changed[:5]}; the learner's log: {log_tail(stack, 'learner')}")
    return n_rows


def log_tail(stack: Stack, service: str, lines: int = 5) -> list[str]:
    path = stack.data_dir / f"{service}.log"
    return path.read_text(errors="replace").splitlines()[-lines:] if path.exists() else []


def teach(stack: Stack, episodes: int) -> list[dict]:
    """Run until every test spot succeeds or `episodes` have been evaluated; returns the evaluations."""
    stack.start_operator("expert")
    assert stack.control("start").ok

    def done():
        evs = stack.history("evaluations")
        solved = any(e["success_rate"] == 1.0 for e in evs)
        return evs if solved or len(evs) >= episodes else None

    def walked() -> int:  # actions the sim has carried out, the eval robots' trials included
        return sum(len(p.read_bytes().splitlines()) for p in stack.data_dir.glob("sim-*.log"))

    # Bounded by progress, not by a total: three stacks side by side on a loaded 2-core machine took over
    # 150 s for what takes 40 s alone.
    evs = wait_progressing(done, walked, 60.0, f"{episodes} evaluated episodes")
    stack.control("pause")
    stack.operator_stop.set()
    return evs
