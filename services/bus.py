"""Zenoh plumbing shared by every service: sessions, typed queries, liveliness.

A :class:`Bus` wraps one Zenoh session. Handlers receive decoded, validated
messages; a malformed payload is logged, counted in ``bus.rejected`` and
answered with an :class:`~teleolearn.contract.ErrorReply` (queries) or
dropped (publications). Nothing malformed reaches service code.
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket
import ssl
import threading
import uuid
from collections import Counter
from pathlib import Path
from typing import Callable

import zenoh

from teleolearn import contract as c
from teleolearn.config import BusConfig

log = logging.getLogger("teleolearn.bus")


LEASE_MS = 3000


def zenoh_config(bus: BusConfig, role: str = "monitor") -> zenoh.Config:
    """The session's Zenoh config; ``role`` picks the certificate when ``bus.certs`` is set."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(bus.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    # A silent link is declared dead after LEASE_MS (Zenoh's default: 10 s) and then re-dialled: a link that
    # was down longer than that comes back by a fresh connection within the retry period below, instead of
    # waiting on TCP's doubling retransmission timer (measured: up to 3 s after a 5 s cut).
    conf.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    if bus.mode == "client":
        # A client keeps retrying its router instead of failing at start.
        conf.insert_json5("connect/timeout_ms", "-1")
        conf.insert_json5("connect/exit_on_failure", "false")
        # ... often: a service is back within about half a second of its link (Zenoh's default waits up to 4 s)
        conf.insert_json5("connect/retry", '{"period_init_ms": 200, "period_max_ms": 500, "period_increase_factor": 1.5}')
    if bus.certs:
        conf.insert_json5("transport/link/tls", json.dumps(tls_settings(bus, role)))
    return conf


def tls_files(bus: BusConfig, role: str) -> tuple[Path, Path, Path]:
    """(ca.pem, <role>.pem, <role>.key) in ``bus.certs``; a missing one is a clear error."""
    d = Path(bus.certs)
    files = (d / "ca.pem", d / f"{role}.pem", d / f"{role}.key")
    for f in files:
        if not f.is_file():
            raise FileNotFoundError(f"bus.certs: {f} is missing (make it with `teleolearn-certs --out {d}`)")
    return files


def tls_settings(bus: BusConfig, role: str) -> dict:
    plain = [e for e in [*bus.connect, *bus.listen] if not e.startswith("tls/")]
    if plain:
        raise ValueError(f"bus.certs is set, so every endpoint must be tls/...: {', '.join(plain)}")
    ca, cert, key = tls_files(bus, role)
    # mTLS both ways (a client that does not enable it never sends its certificate); names are checked.
    tls = {"root_ca_certificate": str(ca), "enable_mtls": True, "verify_name_on_connect": True}
    if bus.listen:
        tls |= {"listen_certificate": str(cert), "listen_private_key": str(key)}
    if bus.connect:
        tls |= {"connect_certificate": str(cert), "connect_private_key": str(key)}
    return tls


class RouterNotTrusted(RuntimeError):
    """The router's certificate is not from the project's CA."""


def check_router(bus: BusConfig, role: str, timeout: float = 2.0) -> None:
    """Check each reachable router against ``ca.pem`` alone before Zenoh connects.

    Zenoh's TLS client trusts the configured CA *and* the public web roots
    (zenoh issue 2711), so a router with a public certificate for the dialled
    name would be accepted; this handshake trusts only the project's CA. A
    router not reachable yet is left to Zenoh's retries (it then checks only
    the name and the union of roots).
    """
    ca, cert, key = tls_files(bus, role)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)  # checks the name; no default roots are loaded
    ctx.minimum_version = ssl.TLSVersion.TLSv1_3
    ctx.load_verify_locations(cafile=str(ca))
    ctx.load_cert_chain(str(cert), str(key))
    for endpoint in bus.connect:
        host, port = endpoint.split("/", 1)[1].split("#", 1)[0].rsplit(":", 1)
        host = host.strip("[]")
        try:
            sock = socket.create_connection((host, int(port)), timeout=timeout)
        except OSError:
            continue
        try:
            with ctx.wrap_socket(sock, server_hostname=host):
                pass
        except ssl.SSLCertVerificationError as e:
            raise RouterNotTrusted(f"the router at {endpoint} shows a certificate not from {ca}: {e.verify_message}") from None
        except (ssl.SSLError, OSError):
            sock.close()


# Every matching queryable, not Zenoh's "best" one: a service that was just killed may still be declared at
# the router for a moment, and a query routed only there would wait out its whole deadline. The first
# valid reply wins.
QUERY_TARGET = zenoh.QueryTarget.ALL


def payload_bytes(payload: zenoh.ZBytes, limit: int) -> bytes:
    """A payload's bytes; one over ``limit`` is refused before it is copied out of Zenoh."""
    if len(payload) > limit:
        raise c.ContractError(f"payload of {len(payload)} bytes is over {limit}")
    return payload.to_bytes()


class QueryFailed(RuntimeError):
    """No valid reply: nobody answered in time, the answer broke the contract, or it was an error.

    ``code`` is the :data:`~teleolearn.contract.ErrorCode`: the ErrorReply's own, ``unavailable``
    when nobody answered, ``internal`` when the only answers broke the contract.
    """

    def __init__(self, message: str, code: c.ErrorCode = "unavailable"):
        super().__init__(message)
        self.code = code


class SentQuery:
    """A query on its way: ``reply()`` blocks until its first valid reply (or raises QueryFailed)."""

    def __init__(self, bus: "Bus", key: str, expected: tuple, timeout: float, replies):
        self.bus, self.key, self.expected, self.timeout, self.replies = bus, key, expected, timeout, replies

    def reply(self) -> c.Message:
        errors, malformed = [], False
        for reply in self.replies:
            if reply.ok is None:
                errors.append(str(reply.err.payload.to_string()) if reply.err else "error")
                continue
            try:
                out = c.decode(payload_bytes(reply.ok.payload, c.max_bytes(*self.expected)),
                               *(self.expected + (c.ErrorReply,)) if self.expected else ())
            except c.ContractError as e:
                self.bus._reject(self.key, e)
                errors.append(str(e))
                malformed = True
                continue
            if isinstance(out, c.ErrorReply):
                raise QueryFailed(f"{self.key}: {out.error}", out.code)
            return out
        why = f"{self.key}: no reply within {self.timeout:.1f} s" + (f" ({'; '.join(errors)})" if errors else "")
        raise QueryFailed(why, "internal" if malformed else "unavailable")


class Stopped(Exception):
    """Asked to stop before the session could open (e.g. while no router was reachable)."""


def open_session(conf: zenoh.Config, stop: threading.Event | None = None) -> zenoh.Session:
    """``zenoh.open``, given up when ``stop`` is set: a client keeps retrying an unreachable router
    inside the call, which neither returns nor lets the calling thread see a signal."""
    if stop is None:
        return zenoh.open(conf)
    box: dict = {}
    done = threading.Event()

    def opener() -> None:
        try:
            box["session"] = zenoh.open(conf)
        except BaseException as e:  # handed to the caller
            box["error"] = e
        finally:
            done.set()

    threading.Thread(target=opener, name="zenoh-open", daemon=True).start()
    while not done.wait(0.05):
        if stop.is_set():
            raise Stopped()
    if "error" in box:
        raise box["error"]
    return box["session"]


class Bus:
    def __init__(self, cfg: BusConfig, service: str, instance: str | None = None,
                 stop: threading.Event | None = None):
        """Open a session; with ``stop``, setting it gives up waiting for the router (raises Stopped)."""
        self.cfg = cfg
        self.keys = c.Keys(cfg.namespace)
        self.service = service
        self.instance = instance or uuid.uuid4().hex[:8]
        if cfg.certs and cfg.mode == "client":
            check_router(cfg, service)
        log.info("opening a Zenoh session (%s) to %s", cfg.mode, ", ".join(cfg.connect) or "nothing")
        self.session = open_session(zenoh_config(cfg, service), stop)
        log.info("Zenoh session open")
        self.rejected: Counter[str] = Counter()  # key expression -> malformed messages seen
        self._lock = threading.Lock()
        self._declared: list = []
        self._closed = False

    # ---- liveliness --------------------------------------------------------
    def announce(self) -> None:
        """Declare this service's liveliness token: ``tl/<ns>/alive/<service>/<instance>``."""
        self._declared.append(
            self.session.liveliness().declare_token(self.keys.alive(self.service, self.instance))
        )

    def alive(self, timeout: float = 2.0) -> dict[str, list[str]]:
        """Which services are up now: service -> instances."""
        up: dict[str, list[str]] = {}
        prefix = self.keys.alive_all[:-2]
        for reply in self.session.liveliness().get(self.keys.alive_all, timeout=timeout):
            if reply.ok is None:
                continue
            rest = str(reply.ok.key_expr)[len(prefix):].split("/")
            if len(rest) == 2:
                up.setdefault(rest[0], []).append(rest[1])
        return up

    def watch_alive(self, callback: Callable[[str, str, bool], None]):
        """callback(service, instance, up) on every token appearing or vanishing."""
        prefix = self.keys.alive_all[:-2]

        def on_sample(sample):
            rest = str(sample.key_expr)[len(prefix):].split("/")
            if len(rest) == 2:
                callback(rest[0], rest[1], sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(self.keys.alive_all, on_sample, history=True)
        self._declared.append(sub)
        return sub

    # ---- pub/sub -----------------------------------------------------------
    def publisher(self, key: str):
        pub = self.session.declare_publisher(key)
        self._declared.append(pub)
        return pub

    def publish(self, pub, msg: c.Message) -> None:
        pub.put(c.encode(msg))

    def subscribe(self, key: str, handler: Callable[[c.Message], None], *expected: type[c.Message]):
        limit = c.max_bytes(*expected)

        def on_sample(sample):
            try:
                msg = c.decode(payload_bytes(sample.payload, limit), *expected)
            except c.ContractError as e:
                self._reject(key, e)
                return
            try:
                handler(msg)
            except Exception:
                log.exception("handler for %s failed", key)

        sub = self.session.declare_subscriber(key, on_sample)
        self._declared.append(sub)
        return sub

    # ---- queries -----------------------------------------------------------
    def serve(self, key: str, handler: Callable[[c.Message], c.Message], *expected: type[c.Message]):
        """Answer queries on ``key``; the handler returns the reply message."""

        limit = c.max_bytes(*expected)

        def on_query(query):
            payload = query.payload
            try:
                msg = c.decode(payload_bytes(payload, limit) if payload is not None else b"", *expected)
            except c.ContractError as e:
                self._reject(key, e)
                query.reply(query.key_expr, c.encode(c.error("invalid", str(e))))
                return
            try:
                reply = c.encode(handler(msg))
            except Exception as e:
                log.exception("query handler for %s failed", key)
                reply = c.encode(c.error("internal", f"{type(e).__name__}: {e}"))
            # Last: Zenoh sends a reply on when the Query is dropped (this callback's return), not at reply():
            # work done after it here would hold the asker up (2 ms of it: 2.5 ms to the asker, not 0.3).
            query.reply(query.key_expr, reply)

        q = self.session.declare_queryable(key, on_query)
        self._declared.append(q)
        return q

    def query(self, key: str, msg: c.Message, *expected: type[c.Message], timeout: float | None = None) -> c.Message:
        """Send one query and return the first valid reply (ErrorReply raises QueryFailed)."""
        return self.send_query(key, msg, *expected, timeout=timeout).reply()

    def send_query(self, key: str, msg: c.Message, *expected: type[c.Message],
                   timeout: float | None = None) -> "SentQuery":
        """Send one query now; its ``reply()`` waits for the answer (as ``query`` does) later, on any thread."""
        timeout = self.cfg.query_timeout_s if timeout is None else timeout
        replies = self.session.get(key, payload=c.encode(msg), timeout=timeout, target=QUERY_TARGET)
        return SentQuery(self, key, expected, timeout, replies)

    async def query_async(self, key: str, msg: c.Message, *expected: type[c.Message],
                          timeout: float | None = None) -> c.Message:
        """``query`` for an asyncio caller: the reply resolves a future, no worker thread is tied up."""
        timeout = self.cfg.query_timeout_s if timeout is None else timeout
        loop = asyncio.get_running_loop()
        done: asyncio.Future = loop.create_future()
        errors: list[str] = []
        malformed: list[bool] = []

        def settle(value) -> None:  # loop thread
            if not done.done():
                (done.set_exception if isinstance(value, Exception) else done.set_result)(value)

        def on_reply(reply) -> None:  # Zenoh's thread: decode, hand over, never block
            if reply.ok is None:
                errors.append(str(reply.err.payload.to_string()) if reply.err else "error")
                return
            try:
                out = c.decode(payload_bytes(reply.ok.payload, c.max_bytes(*expected)),
                               *(expected + (c.ErrorReply,)) if expected else ())
            except c.ContractError as e:
                self._reject(key, e)
                errors.append(str(e))
                malformed.append(True)
                return
            value = QueryFailed(f"{key}: {out.error}", out.code) if isinstance(out, c.ErrorReply) else out
            loop.call_soon_threadsafe(settle, value)

        def on_end() -> None:
            why = f"{key}: no reply within {timeout:.1f} s" + (f" ({'; '.join(errors)})" if errors else "")
            loop.call_soon_threadsafe(settle, QueryFailed(why, "internal" if malformed else "unavailable"))

        self.session.get(key, zenoh.handlers.Callback(on_reply, on_end, indirect=False), target=QUERY_TARGET,
                         payload=c.encode(msg),
                         timeout=timeout)
        return await done

    # ---- housekeeping ------------------------------------------------------
    def _reject(self, key: str, err: Exception) -> None:
        with self._lock:
            self.rejected[key] += 1
        log.warning("rejected a malformed message on %s: %s", key, err)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:
                pass
        self.session.close()


def open_router(listen: list[str], certs: str = "") -> zenoh.Session:
    """A Zenoh router as a Python session: no separate binary is needed.

    With ``certs`` it listens with TLS and mTLS (its own certificate: ``router``) and applies the
    access rules of ``deploy/acl.py``: default deny, one rule set per role.
    """
    bus = BusConfig(mode="router", listen=list(listen), connect=[], certs=certs)
    conf = zenoh_config(bus, "router")
    if certs:
        from teleolearn.deploy.acl import access_control

        conf.insert_json5("access_control", json.dumps(access_control()))
    return zenoh.open(conf)
