"""Honest turn feedback: 100 steps driven from the page (Debian chromium, headless, Playwright).

The stack walks in realtime pace (the kinematic model, short walks), the agent
(a stub policy) proposes about half of the steps with an override window, the
operator taps every move the page offers, and overrides some proposals. Checks:
the page showed "walking" for every step the robot walked (operator's,
override's and the agent's), every tap the page offered was accepted but an
override that reached the arbiter after its window (the page closes it early
by an estimate of the round trip; a spike on a loaded machine can beat it), and
the moves were disabled while the robot walked.
"""

from __future__ import annotations

import random

import pytest

from support.stack import Stack
from teleolearn import contract as c
from teleolearn.deploy.supervisor import free_port
from teleolearn_tools.teleop.http_transport import wait_for_gateway
from teleolearn_tools.testing import StubLearner

pytestmark = pytest.mark.timeout(400)
OP, VIEW = "op-turns-token", "view-turns-token"
STEPS = 100


def test_100_steps_the_card_never_misses_a_walk_and_never_offers_a_refused_turn(browser, tmp_path):
    port = free_port()
    # Moves the kinematic fit does not know (it has the task's default three): each walk then takes
    # sim.action_duration_s, so 100 realtime steps take about a minute, not five.
    moves = "[[0.2, 0.0, 0.0], [0.1, 0.1, 0.5], [0.1, -0.1, -0.5]]"
    sets = [f"gateway.port={port}", f"gateway.operator_token={OP}", f"gateway.viewer_token={VIEW}",
            f"task.actions={moves}", "sim.pace=realtime", "sim.action_duration_s=0.3", "sim.display_hz=20", "arbiter.proposal_grace_s=0.5",
            "arbiter.gated_override_cut=1.0", "eval.enabled=false", "task.max_steps=1000"]
    with Stack(tmp_path / "stack", sets, services=("sim", "arbiter", "gateway")) as st:
        learner = StubLearner(st.cfg)
        try:
            base = f"http://127.0.0.1:{port}"
            wait_for_gateway(base)
            page = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True,
                                       has_touch=True).new_page()
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{base}/?token={OP}")
            # the run starts once the page is live: a step walked before the page connected cannot be on its card
            page.wait_for_selector("#conn[data-state=live]", timeout=15000)
            st.control("start")  # then the mix (a schedule change applies from the step under way)
            assert st.control("set_schedule", schedule=c.Schedule(mode="gated", agent_share=0.5)).ok
            rng = random.Random(7)
            done = lambda: sum(1 for e in st.events if isinstance(e, c.StepDone))  # noqa: E731
            overrides = 0
            while done() < STEPS:
                # wait until the page offers a move (or the robot walks on its own: the agent's step)
                page.wait_for_function("() => (canDrive() && (phase() === 'operator' || phase() === 'proposal'))"
                                       " || phase() === 'walking'", timeout=30000)
                ph = page.evaluate("() => canDrive() ? phase() : 'walking'")
                if ph == "walking":
                    page.wait_for_function("() => phase() !== 'walking'", timeout=30000)
                    continue
                if ph == "proposal" and (overrides >= 15 or rng.random() < 0.6):
                    page.wait_for_function("() => phase() !== 'proposal'", timeout=30000)  # let the agent act
                    continue
                overrides += ph == "proposal"
                page.tap(f"#btn-{rng.choice(['walk', 'walk', 'left', 'right'])}", timeout=5000)
                # from the accepted reply on, the card says walking and the moves are off
                page.wait_for_function("() => !tl.pending", timeout=30000)
            page.wait_for_function(f"() => tl.walks.filter(w => w.done != null).length >= {STEPS}", timeout=30000)
            # the last move tapped may still be walking when the STEPS-th step is done (on a loaded machine)
            accepted = page.evaluate("() => tl.accepted")
            st.wait(lambda: sum(1 for e in st.events if isinstance(e, c.StepDone) and e.decided_by != "agent")
                    >= accepted, 30, "every accepted move walked")
            steps = [e for e in st.events if isinstance(e, c.StepDone)]
            log = page.evaluate("() => tl.log")
            tl = page.evaluate("() => ({taps: tl.taps, accepted: tl.accepted, refused: tl.refused, why: tl.refusals})")
            walked = {(w["episode_id"], w["step"]) for w in page.evaluate("() => tl.walks")}
            by = {k: sum(1 for s in steps if s.decided_by == k) for k in ("operator", "agent", "override")}
            assert all(by.values()), by  # all three kinds of decision were exercised
            missed = [(s.episode_id, s.step, s.decided_by) for s in steps if (s.episode_id, s.step) not in walked]
            assert not missed, missed  # every walk showed "walking…" on the card
            # the only refusal the page cannot rule out: an override whose trip took longer than the page's margin
            # for the 0.5 s window (at most half of it), so the agent's move came first (a spike on a loaded machine)
            # (refused as walking, or as the wrong step once that walk is over)
            assert all(r["phase"] == "proposal" and r["code"] in ("walking", "wrong_step") for r in tl["why"]), (tl, by)
            assert tl["taps"] == tl["accepted"] + tl["refused"] and tl["accepted"] == by["operator"] + by["override"], (tl, by)
            # while walking, never a move offered: no log entry says walking and drivable
            assert not [e for e in log if e[1] == "walking" and e[3]], log[-20:]
            assert not errors, errors
            page.context.close()
        finally:
            learner.close()


def test_override_window_a_tap_at_half_the_window_overrides(browser, tmp_path):
    """The default window (1.5 s in realtime pace) with its countdown; taps at half of it override the agent;
    after the window the proposal is gone. (make bench measures 100 taps: bench/results/supervision.json.)"""
    from teleolearn_tools.testing import tap_overrides

    port = free_port()
    moves = "[[0.2, 0.0, 0.0], [0.1, 0.1, 0.5], [0.1, -0.1, -0.5]]"
    sets = [f"gateway.port={port}", f"gateway.operator_token={OP}", f"gateway.viewer_token={VIEW}",
            f"task.actions={moves}", "sim.pace=realtime", "sim.action_duration_s=0.3", "arbiter.schedule=agent",
            "eval.enabled=false", "task.max_steps=1000"]
    with Stack(tmp_path / "stack", sets, services=("sim", "arbiter", "gateway")) as st:
        learner = StubLearner(st.cfg)
        try:
            base = f"http://127.0.0.1:{port}"
            wait_for_gateway(base)
            st.control("start")
            page = browser.new_context(viewport={"width": 390, "height": 844}, is_mobile=True,
                                       has_touch=True).new_page()
            page.goto(f"{base}/?token={OP}")
            page.wait_for_selector("#conn[data-state=live]", timeout=15000)
            # the countdown is on screen, then the proposal goes away and the agent walks
            # each look is taken in the page at the moment of the phase: a 0.3 s walk can be over, and the next
            # proposal up, between two calls from here on a loaded machine
            look = """(want) => phase() === want && {proposal: !$('proposal').hidden, countdown: $('countdown-s').textContent,
                       deadline_s: tl.proposal && tl.proposal.deadline_s, walk_enabled: !$('btn-walk').disabled,
                       qvals: !$('qvals').hidden}"""
            seen = page.wait_for_function(look, arg="proposal", timeout=30000).json_value()
            assert seen["proposal"] and seen["countdown"].endswith(" s") and seen["deadline_s"] == 1.5, seen
            assert seen["walk_enabled"] and seen["qvals"], seen
            seen = page.wait_for_function(look, arg="walking", timeout=10000).json_value()
            assert not seen["proposal"] and not seen["walk_enabled"], seen
            got = tap_overrides(page, 10)
            print("tap to accept, ms: p50 %.1f p95 %.1f" % (got["tap_to_accept_ms_p50"], got["tap_to_accept_ms_p95"]))
            assert got["overrides"] == 10, "\n".join(map(str, got["taps"]))  # latency (target p95 < 100 ms): printed here, make bench
            # at half the window, never earlier; a browser timer fires up to ~0.2 s late on a loaded machine
            assert all(0.7 < t["landed_s"] < 1.0 for t in got["taps"]), "\n".join(map(str, got["taps"]))
            steps = [e for e in st.events if isinstance(e, c.StepDone)]
            assert sum(1 for s in steps if s.decided_by == "override") == 10
            # how early the page closes a 1.5 s window: 1.5 times the median round trip, so one hiccup (or a
            # slow first command) does not take half of the window from the next taps, while a slow link does;
            # never more than half of it, or the page would never send another command to learn from
            margin = "(ms) => { const keep = tl.commandMs; tl.commandMs = ms; const m = windowMargin(1500); " \
                     "tl.commandMs = keep; return m; }"
            assert page.evaluate(margin, [40] * 9 + [600]) == 150
            assert page.evaluate(margin, [600]) == 150
            assert page.evaluate(margin, [40] * 4 + [400] * 6) == 600
            assert page.evaluate(margin, [2000] * 10) == 750
            page.context.close()
        finally:
            learner.close()
