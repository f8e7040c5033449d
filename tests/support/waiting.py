"""Waiting for a condition in a test: polled, bounded, and saying what was awaited when it times out."""

from __future__ import annotations

import json
import time

import zenoh


def wait_until(predicate, timeout: float, what: str, poll: float = 0.2):
    """The predicate's first truthy value within ``timeout`` seconds; TimeoutError naming ``what`` otherwise."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")


def wait_progressing(predicate, progress, stall_s: float, what: str, poll: float = 0.5):
    """The predicate's first truthy value, however long that takes while ``progress()`` keeps changing;
    TimeoutError naming ``what`` once it has not changed for ``stall_s`` seconds (a stuck run, not a slow
    machine: on a loaded one the same work takes several times as long)."""
    last, since = progress(), time.monotonic()
    while True:
        value = predicate()
        if value:
            return value
        now = progress()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since > stall_s:
            raise TimeoutError(f"no progress for {stall_s:.0f} s (at {last!r}) waiting for {what}")
        time.sleep(poll)


def raw_client(endpoint: str, tls: dict) -> zenoh.Session:
    """A bare Zenoh client (no teleolearn Bus): what an outsider's session can and cannot do."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    if tls:
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    return zenoh.open(conf)
