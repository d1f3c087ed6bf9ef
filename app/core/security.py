"""Passwords (argon2id), opaque login/share tokens, and login rate limiting.

Tokens are 256-bit random strings handed to the client once; the database keeps only their SHA-256,
so a copy of the database lets nobody log in. Password hashes use argon2-cffi's defaults (argon2id,
RFC 9106 low-memory profile); ``needs_rehash`` upgrades old hashes at the next login.
"""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections import deque

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

_hasher = PasswordHasher()

# Verified when a username does not exist, so a miss costs the same time as a wrong password.
_DUMMY_HASH = _hasher.hash(secrets.token_urlsafe(16))

TOKEN_BYTES = 32


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    """True when ``password`` matches; constant work whether or not the user exists (hash None)."""
    try:
        return _hasher.verify(password_hash or _DUMMY_HASH, password) and password_hash is not None
    except (VerificationError, InvalidHashError):
        return False


def needs_rehash(password_hash: str) -> bool:
    return _hasher.check_needs_rehash(password_hash)


def new_token() -> str:
    """A fresh random token (URL-safe, 43 characters)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def token_hash(token: str) -> str:
    """What the database stores for a token: hex SHA-256 (tokens are random, so no salt is needed)."""
    return hashlib.sha256(token.encode("utf-8", "surrogateescape")).hexdigest()


def same(a: str, b: str) -> bool:
    """Constant-time string comparison."""
    return secrets.compare_digest(a.encode("utf-8", "surrogateescape"), b.encode("utf-8", "surrogateescape"))


def random_password() -> str:
    return secrets.token_urlsafe(15)  # 20 characters, 120 bits


class LoginLimiter:
    """Counts failed logins per key (client address, username) in a sliding window.

    ``retry_after(keys)`` is 0 while every key has fewer than its limit of failures in the last
    ``window_s`` seconds, else the seconds until the oldest failure of the blocked key leaves the window.
    In memory, per server process: enough for one server; a restart forgets the counts.
    """

    def __init__(self, *, window_s: float, limits: dict[str, int]) -> None:
        self.window_s = window_s
        self.limits = limits  # key prefix ("ip", "user") -> max failures per window
        self._fails: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> deque[float]:
        q = self._fails.setdefault(key, deque())
        while q and now - q[0] >= self.window_s:
            q.popleft()
        return q

    def retry_after(self, keys: list[str], *, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        wait = 0.0
        with self._lock:
            for key in keys:
                q = self._recent(key, now)
                limit = self.limits[key.split(":", 1)[0]]
                if len(q) >= limit:
                    wait = max(wait, self.window_s - (now - q[len(q) - limit]))
            if len(self._fails) > 10_000:  # forget idle keys (many distinct usernames or addresses)
                for k in [k for k, q in self._fails.items() if not q]:
                    del self._fails[k]
        return wait

    def failed(self, keys: list[str], *, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        with self._lock:
            for key in keys:
                self._recent(key, now).append(now)

    def succeeded(self, key: str) -> None:
        with self._lock:
            self._fails.pop(key, None)
