"""The operator's chain, and WebSocket fan-out, through the real gateway.

1. Baseline: a bare Zenoh query/reply round trip between two processes
   (this one and an echo process) through the same kind of router.
2. Operator step: the operator's HTTP command at the gateway, through the
   arbiter and the sim (kinematic, fast pace), to the resulting state on
   the gateway's WebSocket; median and p99 over >= 1000 steps. Every
   service is its own process, as in `make up`. Also the backbone alone
   (the same step with the command and the result over Zenoh). The three
   are measured in alternating rounds: the machine's speed drifts. Each
   round also times steps and round trips paced as an operator's are (the
   next one 200 ms after the last): on this kind of VM an idle process wakes
   slowly, so a paced step costs more than a back-to-back one, and so does
   its baseline.
3. Fan-out: a gateway process streams sim states published at 30 Hz to N
   viewers (in another process); per N, delivery latency p50/p99 (publish to
   receipt) and the share of frames delivered. ``viewers_at_30hz`` is the
   largest N with p99 < 50 ms and >= 99 % of frames delivered to every viewer.

Writes bench/results/chain.json. `python bench/bench_chain.py --quick` for a short run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import queue
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
OP_TOKEN, VIEW_TOKEN = "bench-operator", "bench-viewer"
# The paced rounds: an operator's next command 200 ms after the turn (a quick person), so every process
# is idle when the command comes, as between a person's clicks. Back to back, each step's tail (the turn,
# the outbox 50 ms later, the learner's ingest) and the next step overlap, and the caches stay hot.
OPERATOR_GAP_S = 0.2


def cpu_s(pid: int) -> float:
    """A process's CPU time (user + system, every thread) from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(xs, q):
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = (len(xs) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


# ---- child modes --------------------------------------------------------------

def echo_main(endpoint: str, namespace: str) -> None:
    """A bare Zenoh queryable that answers every query with its payload."""
    import zenoh

    from teleolearn.bus import zenoh_config
    from teleolearn.config import BusConfig

    session = zenoh.open(zenoh_config(BusConfig(namespace=namespace, connect=[endpoint])))
    key = f"tl/{namespace}/bench/echo"
    q = session.declare_queryable(key, lambda query: query.reply(query.key_expr, query.payload.to_bytes()))
    token = session.liveliness().declare_token(f"tl/{namespace}/alive/echo/bench")
    print("ready", flush=True)
    sys.stdin.readline()
    token.undeclare()
    q.undeclare()
    session.close()


class _Viewer(asyncio.Protocol):
    """A minimal WebSocket client (RFC 6455 framing by hand): cheap enough that 500 of them in one
    process measure the gateway, not the client library."""

    def __init__(self, host: str, path: str, on_text, connected):
        self.host, self.path, self.on_text, self.connected = host, path, on_text, connected
        self.buf = bytearray()
        self.open = False
        self.transport = None

    def connection_made(self, transport):
        import base64

        self.transport = transport
        key = base64.b64encode(os.urandom(16)).decode()
        transport.write((f"GET {self.path} HTTP/1.1\r\nHost: {self.host}\r\nUpgrade: websocket\r\n"
                         f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())

    def data_received(self, data):
        now = time.time()
        self.buf += data
        if not self.open:
            end = self.buf.find(b"\r\n\r\n")
            if end < 0:
                return
            if not self.buf.startswith(b"HTTP/1.1 101"):
                raise RuntimeError(bytes(self.buf[:80]))
            del self.buf[:end + 4]
            self.open = True
            self.connected()
        buf = self.buf
        while len(buf) >= 2:
            op, ln = buf[0] & 0x0F, buf[1] & 0x7F
            i = 2
            if ln == 126:
                if len(buf) < 4:
                    return
                ln, i = int.from_bytes(buf[2:4], "big"), 4
            elif ln == 127:
                if len(buf) < 10:
                    return
                ln, i = int.from_bytes(buf[2:10], "big"), 10
            if len(buf) < i + ln:
                return
            payload = bytes(buf[i:i + ln])
            del buf[:i + ln]
            if op == 1:
                self.on_text(payload, now)
            elif op == 9:  # ping: answer with a masked pong
                mask = os.urandom(4)
                self.transport.write(bytes([0x8A, 0x80 | len(payload)]) + mask
                                     + bytes(b ^ mask[j % 4] for j, b in enumerate(payload)))


def viewers_main(url: str, n: int) -> None:
    """N viewers on one event loop; on 'go S0 S1' (stdin) report what each got of seq S0..S1."""
    import re
    from urllib.parse import urlsplit

    u = urlsplit(url)
    path = u.path + ("?" + u.query if u.query else "")
    seq_re = re.compile(rb'"seq":(\d+),"t":([0-9.e+-]+)')
    lat: list[list] = [[] for _ in range(n)]

    async def run():
        loop = asyncio.get_running_loop()
        ready = asyncio.Event()
        count = [0]

        def connected():
            count[0] += 1
            if count[0] == n:
                ready.set()

        def make(i):
            def on_text(payload: bytes, now: float):
                if payload.startswith(b'{"seq":') and b'"kind":"state"' in payload[:40]:
                    m = seq_re.search(payload, 40)
                    if m:
                        lat[i].append((int(m.group(1)), now - float(m.group(2))))
            return lambda: _Viewer(u.netloc, path, on_text, connected)

        transports = []
        for i in range(n):
            t, _ = await loop.create_connection(make(i), u.hostname, u.port)
            transports.append(t)
            if i % 25 == 24:
                await asyncio.sleep(0.01)
        await asyncio.wait_for(ready.wait(), 60)
        print("ready", flush=True)
        line = await loop.run_in_executor(None, sys.stdin.readline)
        _, s0, s1 = line.split()
        s0, s1 = int(s0), int(s1)
        await asyncio.sleep(0.5)  # stragglers
        for t in transports:
            t.close()
        want = s1 - s0 + 1
        per = [len({s for s, _ in lat[i] if s0 <= s <= s1}) / want for i in range(n)]
        lats = [1000 * x for i in range(n) for (s, x) in lat[i] if s0 <= s <= s1]
        print(json.dumps({"delivered_min": min(per), "delivered_mean": sum(per) / n,
                          "p50_ms": pct(lats, 0.5), "p99_ms": pct(lats, 0.99), "max_ms": max(lats) if lats else None,
                          "frames": want}), flush=True)

    asyncio.run(run())


# ---- the stack ------------------------------------------------------------------

def make_stack(services, sets, data_dir):
    from teleolearn import config as config_mod
    from teleolearn.deploy.supervisor import Supervisor, free_port

    port = free_port()
    cfg = config_mod.load("default", sets=list(sets))
    cfg.bus.namespace = "bench" + uuid.uuid4().hex[:8]
    cfg.bus.connect = [f"tcp/127.0.0.1:{port}"]
    cfg.gateway.host = "127.0.0.1"
    cfg.gateway.port = free_port()
    cfg.gateway.operator_token, cfg.gateway.viewer_token = OP_TOKEN, VIEW_TOKEN
    # The router in its own process, as `make up` runs it (in this process it would share its threads'
    # CPUs with the client's, and a round trip would cross one process fewer than the operator's hops do).
    sup = Supervisor(cfg, data_dir, services, quiet=True)
    sup.start(timeout=60)
    return cfg, sup


class Echo:
    """The baseline's far end: a bare Zenoh queryable in its own process; ``rtt(n)`` times n round trips."""

    def __init__(self, cfg, bus):
        from teleolearn import contract as c

        self.bus, self.key = bus, f"tl/{cfg.bus.namespace}/bench/echo"
        self.payload = c.encode(c.OperatorCommand(episode_id=str(uuid.uuid4()), step=12, action=1))
        self.child = subprocess.Popen([sys.executable, __file__, "--echo", cfg.bus.connect[0], cfg.bus.namespace],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.child.stdout.readline().strip() == "ready"
        end = time.monotonic() + 10
        while not bus.alive(timeout=0.5).get("echo") and time.monotonic() < end:
            time.sleep(0.05)
        self.rtt(50)  # warm-up

    def rtt(self, n: int, gap_s: float = 0.0) -> list[float]:
        out = []
        for _ in range(n):
            if gap_s:
                time.sleep(gap_s)
            t0 = time.perf_counter()
            replies = list(self.bus.session.get(self.key, payload=self.payload, timeout=5.0))
            dt = time.perf_counter() - t0
            assert replies and replies[0].ok is not None
            out.append(1000 * dt)
        return out

    def close(self) -> None:
        self.child.stdin.write("\n")
        self.child.stdin.flush()
        self.child.wait(10)


class _Stream(_Viewer):
    """The operator's WebSocket on the benchmark's event loop, each frame stamped on receipt."""

    def __init__(self, host, path, frames: asyncio.Queue, connected):
        super().__init__(host, path, self._text, connected)
        self.frames = frames

    def _text(self, payload: bytes, now: float) -> None:
        self.frames.put_nowait((time.perf_counter(), json.loads(payload)))


# Long (~160 lines): one event loop's state (sockets, frame parser, four interleaved timings) shared by closures.
async def _operator_steps(host: str, port: int, n: int, bus, echo: Echo, rounds: int, pids: dict) -> dict:
    """One asyncio loop, no threads: raw HTTP/1.1 keep-alive for commands, raw WebSocket for frames.

    ``rounds`` rounds, each: bare round trips (the baseline), operator steps through the gateway, then
    steps around it (OperatorCommand and StepDone over Zenoh: the backbone alone). The machine's speed
    drifts within minutes (the round trip alone by 2x), so the three are measured side by side. The
    backbone rounds need this process subscribed to the arbiter's events; the subscription exists only
    during them: a subscriber in the measuring process is no part of the operator's step. ``pids``: the
    processes whose CPU time the operator steps cost (a diagnosis: where a step's work is done)."""
    from teleolearn import contract as c

    loop = asyncio.get_running_loop()
    frames: asyncio.Queue = asyncio.Queue()
    opened = asyncio.Event()
    await loop.create_connection(
        lambda: _Stream(f"{host}:{port}", f"/ws?token={OP_TOKEN}&client_id=bench", frames, opened.set), host, port)
    await asyncio.wait_for(opened.wait(), 10)
    conn = list(await asyncio.open_connection(host, port))  # [reader, writer]
    head = (f"Host: {host}:{port}\r\nAuthorization: Bearer {OP_TOKEN}\r\nX-Client-Id: bench\r\n"
            "Content-Type: application/json\r\n")

    async def post(path: str, body=None):
        data = json.dumps(body).encode() if body is not None else b""
        request = f"POST {path} HTTP/1.1\r\n{head}Content-Length: {len(data)}\r\n\r\n".encode() + data
        reader, writer = conn
        writer.write(request)
        status_line = await reader.readline()
        if not status_line:  # the gateway closes a keep-alive connection left idle (its header timeout)
            conn[:] = reader, writer = await asyncio.open_connection(host, port)
            writer.write(request)
            status_line = await reader.readline()
        length = 0
        while True:
            line = await reader.readline()
            if line in (b"\r\n", b""):
                break
            if line.lower().startswith(b"content-length:"):
                length = int(line.split(b":")[1])
        payload = await reader.readexactly(length)
        return int(status_line.split()[1]), json.loads(payload)

    async def next_turn():
        while True:
            _, f = await asyncio.wait_for(frames.get(), 10)
            d = f.get("data") or {}
            if f["kind"] == "event" and d.get("type") == "turn" and d.get("who") == "operator":
                return d

    status, body = await post("/api/episode/start")
    assert status == 200, body
    turn = await next_turn()
    actions = (0, 1, 0, 2)
    i = 0

    async def http_steps(k: int, gap_s: float, out: dict) -> None:
        """k operator steps, each ``gap_s`` after the previous step's next turn (0: back to back)."""
        nonlocal turn, i
        cpu0 = {name: cpu_s(pid) for name, pid in pids.items()}
        for _ in range(k):
            if gap_s:
                await asyncio.sleep(gap_s)
            t0 = time.perf_counter()
            status, body = await post("/api/command", {"episode_id": turn["episode_id"], "step": turn["step"],
                                                       "action": actions[i % 4]})
            t_reply = time.perf_counter()
            i += 1
            if status != 200:
                out["refused"] += 1
                turn = await next_turn()
                continue
            # The resulting state: the sim's state frame or the arbiter's step event (which carries the
            # same state), whichever reaches the WebSocket first (two publishers: no order between them).
            t_step, seq, seen = None, None, {}
            while True:
                t, f = await asyncio.wait_for(frames.get(), 10)
                d = f.get("data") or {}
                if f["kind"] == "state" and not d.get("walking"):
                    seen[d["seq"]] = t
                elif f["kind"] == "event" and d.get("type") == "step" and d.get("step") == turn["step"]:
                    t_step, seq = t, d["state"]["seq"]
                elif t_step is not None and f["kind"] == "event" and d.get("type") == "turn" and d.get("who") == "operator":
                    turn = d
                    break
            out["steps"].append(1000 * (min(t_step, seen.get(seq, t_step)) - t0))
            out["replies"].append(1000 * (t_reply - t0))
            out["turns"].append(1000 * (t - t0))
        for name, pid in pids.items():
            out["cpu"][name] += cpu_s(pid) - cpu0[name]
        out["n"] += k

    def zenoh_steps(turn: dict, k: int) -> dict:
        zq: queue.Queue = queue.Queue()
        sub = bus.subscribe(bus.keys.arbiter_events, lambda m: zq.put((time.perf_counter(), m)))
        nonlocal i
        for _ in range(k):
            t0 = time.perf_counter()
            r = bus.query(bus.keys.arbiter_cmd, c.OperatorCommand(episode_id=turn["episode_id"], step=turn["step"],
                                                                action=actions[i % 4]), c.CommandReply)
            i += 1
            assert r.accepted, r.reason
            t_step = None
            while True:
                t, m = zq.get(timeout=10)
                if isinstance(m, c.StepDone) and m.step == turn["step"] and m.episode_id == turn["episode_id"]:
                    t_step = t
                elif isinstance(m, c.Turn) and m.who == "operator" and t_step is not None:
                    direct.append(1000 * (t_step - t0))
                    turn = m.model_dump(mode="json")
                    break
        sub.undeclare()
        return turn

    def regime() -> dict:
        return {"steps": [], "replies": [], "turns": [], "refused": 0, "n": 0, "cpu": dict.fromkeys(pids, 0.0)}

    rtt, rtt_paced, direct = [], [], []
    hot, paced = regime(), regime()
    per_round, warm = -(-n // rounds), 20  # the first round's first 20 steps warm up (caches, the episode's set-up)
    per_paced = max(10, per_round // 8)
    for r in range(rounds):
        rtt += echo.rtt(2 * per_round)
        await http_steps(per_round + (warm if r == 0 else 0), 0.0, hot)
        if r == 0:
            for key in ("steps", "replies", "turns"):
                del hot[key][:warm]
        turn = zenoh_steps(turn, per_round // 2 + (warm if r == 0 else 0))
        if r == 0:
            del direct[:warm]
        # The backbone steps' frames still reach the WebSocket after their last reply: skip them up to the
        # turn the backbone round ended on (a stale turn would be refused as another step or episode).
        while True:
            _, f = await asyncio.wait_for(frames.get(), 10)
            d = f.get("data") or {}
            if (f["kind"] == "event" and d.get("type") == "turn" and d.get("who") == "operator"
                    and (d["episode_id"], d["step"]) == (turn["episode_id"], turn["step"])):
                break
        rtt_paced += echo.rtt(per_paced, gap_s=OPERATOR_GAP_S)
        await http_steps(per_paced, OPERATOR_GAP_S, paced)
    conn[1].close()

    def figures(prefix: str, reg: dict) -> dict:
        return {f"{prefix}_ms_p50": pct(reg["steps"], 0.5), f"{prefix}_ms_p99": pct(reg["steps"], 0.99),
                f"{prefix}_ms_mean": statistics.fmean(reg["steps"]),
                f"{prefix}_steps": len(reg["steps"]), f"{prefix}_refused": reg["refused"],
                f"{prefix}_http_reply_ms_p50": pct(reg["replies"], 0.5),
                f"{prefix}_next_turn_ms_p50": pct(reg["turns"], 0.5),
                f"cpu_ms_per_{prefix}": {k: round(1000 * v / reg["n"], 3) for k, v in reg["cpu"].items()}}

    out = {"rounds": rounds, "zenoh_rtt_ms_p50": pct(rtt, 0.5), "zenoh_rtt_ms_p99": pct(rtt, 0.99),
           "zenoh_rtts": len(rtt), "steps": len(hot["steps"]), "refused": hot["refused"],
           "zenoh_step_ms_p50": pct(direct, 0.5), "zenoh_step_ms_p99": pct(direct, 0.99), "zenoh_steps": len(direct),
           "operator_step_ms_p50": pct(hot["steps"], 0.5), "operator_step_ms_p99": pct(hot["steps"], 0.99),
           "operator_step_ms_mean": statistics.fmean(hot["steps"]),
           "http_reply_ms_p50": pct(hot["replies"], 0.5), "http_reply_ms_p99": pct(hot["replies"], 0.99),
           "next_turn_ms_p50": pct(hot["turns"], 0.5), "next_turn_ms_p99": pct(hot["turns"], 0.99),
           "cpu_ms_per_operator_step": {k: round(1000 * v / hot["n"], 3) for k, v in hot["cpu"].items()},
           "operator_gap_ms": 1000 * OPERATOR_GAP_S,
           "zenoh_rtt_paced_ms_p50": pct(rtt_paced, 0.5), "zenoh_rtt_paced_ms_p99": pct(rtt_paced, 0.99)}
    out.update(figures("operator_step_paced", paced))
    out["operator_step_paced_vs_zenoh_rtt_paced"] = out["operator_step_paced_ms_p50"] / out["zenoh_rtt_paced_ms_p50"]
    return out


def operator_steps(cfg, sup, n: int, rounds: int) -> dict:
    from teleolearn.bus import Bus

    bus = Bus(cfg.bus, "bench-operator")
    echo = Echo(cfg, bus)
    pids = {name: ch.proc.pid for name, ch in sup.children.items()} | {"bench (client)": os.getpid()}
    try:
        return asyncio.run(_operator_steps(cfg.gateway.host, cfg.gateway.port, n, bus, echo, rounds, pids))
    finally:
        echo.close()
        bus.close()


def _fanout_level(pub, url: str, n: int, seconds: float, hz: float, seq: int) -> tuple[dict, int]:
    from teleolearn import contract as c

    child = subprocess.Popen([sys.executable, __file__, "--viewers", url, str(n)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        line = child.stdout.readline().strip()
        if line != "ready":
            return {"viewers": n, "error": f"viewers did not connect ({line!r})", "ok": False}, seq
        time.sleep(0.3)
        s0 = seq + 1
        period = 1.0 / hz
        t_next = time.perf_counter()
        end = t_next + seconds
        while t_next < end:
            seq += 1
            st = c.State(robot="operator", seq=seq, t=time.time(), pose=(1.0, 2.0, 0.5), ball=(3.0, 1.0),
                         distance=2.2, angle=-0.4, walking=True, fidelity="kinematic", physics=False)
            pub.put(c.encode(st))
            t_next += period
            time.sleep(max(0.0, t_next - time.perf_counter()))
        child.stdin.write(f"go {s0} {seq}\n")
        child.stdin.flush()
        res = json.loads(child.stdout.readline())
    finally:
        child.stdin.close()
        child.wait(30)
    res["viewers"] = n
    res["ok"] = res["p99_ms"] < 50.0 and res["delivered_min"] >= 0.99
    return res, seq


def fanout(cfg, levels, seconds: float, hz: float = 30.0) -> list[dict]:
    from teleolearn.bus import Bus

    bus = Bus(cfg.bus, "bench-sim")
    pub = bus.publisher(bus.keys.sim_state("operator"))
    url = f"ws://{cfg.gateway.host}:{cfg.gateway.port}/ws?token={VIEW_TOKEN}"
    seq = 0
    rows = []
    try:
        failed_in_a_row = 0
        for n in levels:
            attempts = []
            for attempt in range(2):  # a level that fails is measured once more (a shared, busy machine)
                res, seq = _fanout_level(pub, url, n, seconds, hz, seq)
                attempts.append(res)
                if res.get("ok"):
                    break
            res = dict(attempts[-1], attempts=len(attempts))
            if len(attempts) > 1:
                res["first_attempt"] = {k: attempts[0].get(k) for k in ("p50_ms", "p99_ms", "delivered_min", "ok")}
            rows.append(res)
            if "error" in res:
                print(f"  {n:4d} viewers: {res['error']}", flush=True)
                break
            print(f"  {n:4d} viewers: p50 {res['p50_ms']:6.2f} ms  p99 {res['p99_ms']:6.2f} ms  "
                  f"delivered min {100 * res['delivered_min']:6.2f} %  {'ok' if res['ok'] else 'FAIL'}"
                  + (" (2nd attempt)" if len(attempts) > 1 else ""), flush=True)
            failed_in_a_row = 0 if res["ok"] else failed_in_a_row + 1
            if failed_in_a_row == 2:
                break
    finally:
        bus.close()
    return rows


def summary(out: dict) -> list[str]:
    """The operator step's rows of the table: back to back and at an operator's pace, each beside its baseline."""
    cpu, cpu_paced = out["cpu_ms_per_operator_step"], out["cpu_ms_per_operator_step_paced"]
    gap = out["operator_gap_ms"]
    return [
        "| figure | back to back | paced (next command %.0f ms after the turn) | target |" % gap,
        "|---|---|---|---|",
        f"| bare Zenoh RTT p50 (baseline) | {out['zenoh_rtt_ms_p50']:.3f} ms | {out['zenoh_rtt_paced_ms_p50']:.3f} ms | |",
        f"| operator step p50 | {out['operator_step_ms_p50']:.2f} ms | {out['operator_step_paced_ms_p50']:.2f} ms | <= 5 ms |",
        f"| operator step p99 | {out['operator_step_ms_p99']:.2f} ms | {out['operator_step_paced_ms_p99']:.2f} ms | <= 20 ms |",
        f"| step / RTT | {out['operator_step_ms_p50'] / out['zenoh_rtt_ms_p50']:.1f} x | "
        f"{out['operator_step_paced_vs_zenoh_rtt_paced']:.1f} x | <= 8 x |",
        f"| HTTP reply p50 | {out['http_reply_ms_p50']:.2f} ms | {out['operator_step_paced_http_reply_ms_p50']:.2f} ms | |",
        f"| CPU per step, all processes | {sum(cpu.values()):.2f} ms | {sum(cpu_paced.values()):.2f} ms | |",
        f"| steps (refused) | {out['steps']} ({out['refused']}) | {out['operator_step_paced_steps']} "
        f"({out['operator_step_paced_refused']}) | |",
        f"| the step without the gateway p50 / p99 | {out['zenoh_step_ms_p50']:.2f} / {out['zenoh_step_ms_p99']:.2f} ms "
        "| | backbone alone |",
        "CPU ms per step back to back: " + ", ".join(f"{k} {v:.2f}" for k, v in cpu.items()),
        "CPU ms per step paced: " + ", ".join(f"{k} {v:.2f}" for k, v in cpu_paced.items()),
        f"(load average {os.getloadavg()[0]:.1f} now, {os.cpu_count()} CPUs)",
    ]


# Long (74 lines): the benchmark's table, row by row, in the order it prints; each row a few lines.
def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--echo", nargs=2)
    ap.add_argument("--viewers", nargs=2)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=5, help="rounds of baseline, operator steps and backbone steps")
    ap.add_argument("--step-only", action="store_true", help="the operator step and its baseline only (no fan-out, "
                    "no results file)")
    args = ap.parse_args()
    if args.echo:
        return echo_main(*args.echo)
    if args.viewers:
        return viewers_main(args.viewers[0], int(args.viewers[1]))

    n_steps = 200 if args.quick else args.steps
    levels = [1, 50, 100, 200] if args.quick else [1, 25, 50, 100, 200, 300, 400, 500, 750, 1000]
    seconds = 2.0 if args.quick else 6.0
    out: dict = {"name": "chain", "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                              "platform": platform.platform()},
                 "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                 "load_average_at_start": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        sets = ["sim.fidelity=kinematic", "sim.pace=fast", "arbiter.schedule=operator", "learner.train=false",
                "eval.enabled=false"]  # episodes of the default 100 steps: the robot stays inside the world
        cfg, sup = make_stack(("sim", "learner", "arbiter", "gateway"), sets, Path(tmp) / "chain")
        try:
            print(f"operator step x{n_steps}: HTTP command -> gateway -> arbiter -> sim (kinematic, fast) -> "
                  f"state on the WebSocket, in {args.rounds} rounds, each beside the bare Zenoh round trip (query/"
                  "reply, two processes, through the router) and steps around the gateway (Zenoh only) ...", flush=True)
            out.update(operator_steps(cfg, sup, n_steps, args.rounds))
        finally:
            sup.stop()
        if args.step_only:
            for line in summary(out):
                print(line)
            return
        cfg, sup = make_stack(("gateway",), ["sim.display_hz=30"], Path(tmp) / "fanout")
        try:
            print("WebSocket fan-out at 30 Hz (states published on the bus, viewers in another process):", flush=True)
            rows = fanout(cfg, levels, seconds)
        finally:
            sup.stop()
    out["fanout_30hz"] = rows
    out["load_average_at_end"] = os.getloadavg()
    passing = [r["viewers"] for r in rows if r.get("ok")]
    out["viewers_at_30hz"] = max(passing) if passing else 0
    out["viewers_tested_max"] = max(r["viewers"] for r in rows)
    out["operator_step_vs_zenoh_rtt"] = out["operator_step_ms_p50"] / out["zenoh_rtt_ms_p50"]
    out["targets"] = {"operator_step_ms_p50": 5.0, "operator_step_ms_p99": 20.0, "viewers_at_30hz": 200}

    print()
    for line in summary(out):
        print(line)
    print(f"viewers at 30 Hz: {out['viewers_at_30hz']} (tested up to {out['viewers_tested_max']}; target >= 200)")
    print(f"(load average {out['load_average_at_start'][0]:.1f} at the start, {out['load_average_at_end'][0]:.1f} at the end, "
          f"{os.cpu_count()} CPUs: tail latencies follow the machine's load)")
    RESULTS.mkdir(exist_ok=True)
    tmp_path = RESULTS / "chain.json.tmp"
    tmp_path.write_text(json.dumps(out, indent=1))
    tmp_path.replace(RESULTS / "chain.json")
    print(f"wrote {RESULTS / 'chain.json'}")


if __name__ == "__main__":
    main()
