"""SQLite as both services' store: WAL, synchronous=FULL, real transactions, one lock.

A store opens its file with :func:`connect`, decorates its public methods
with :func:`locked` (one connection is shared by a service's threads, so
transactions must never interleave) and writes inside :class:`Transaction`.
"""

from __future__ import annotations

import sqlite3
from functools import wraps
from pathlib import Path


def connect(path: Path, schema: str) -> sqlite3.Connection:
    path.parent.mkdir(parents=True, exist_ok=True)
    db = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    db.execute("PRAGMA journal_mode=WAL")
    db.execute("PRAGMA synchronous=FULL")  # a commit is on disk before we acknowledge it
    db.executescript(schema)
    return db


def locked(method):
    """Each decorated method runs alone (``self.lock``), so transactions never interleave."""

    @wraps(method)
    def inner(self, *args, **kwargs):
        with self.lock:
            return method(self, *args, **kwargs)

    return inner


class Transaction:
    """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any error: all of it or none of it.

    (With isolation_level=None, sqlite3's own ``with connection:`` does not open a transaction.)
    """

    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self) -> sqlite3.Connection:
        self.db.execute("BEGIN IMMEDIATE")
        return self.db

    def __exit__(self, exc_type, *_) -> bool:
        self.db.execute("ROLLBACK" if exc_type else "COMMIT")
        return False
