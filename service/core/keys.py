"""API keys: who a request is (:class:`Principal`), from ``RENDER_API_KEYS``,
``RENDER_API_KEYS_FILE`` (re-read on SIGHUP) and ``RENDER_ADMIN_KEYS``.

A key is given as ``name:key`` or as a plain key (named ``key-`` + 8 hex digits of its hash).
The name is what logs and metrics show; the key itself is only ever compared (in constant
time, against every configured key) and hashed: a job records
``HMAC-SHA256(secret, key)``, the secret being ``RENDER_KEY_HASH_SECRET`` or one made once and
kept in the job database, so every replica computes the same owner.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import re
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger("service.keys")

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class Principal:
    """The caller: its key's name, the key's hash (the owner of its jobs), admin or not."""

    name: str
    owner: str
    admin: bool = False


class KeyConfigError(ValueError):
    """A key setting or key file that cannot be used (the message never quotes a key)."""


def owner_hash(secret: bytes, key: str) -> str:
    """What a job stores about the key that made it."""
    return hmac.new(secret, key.encode(), hashlib.sha256).hexdigest()


def parse_entries(entries: list[str], where: str) -> list[tuple[str | None, str]]:
    """``[(name or None, key)]`` from ``name:key`` / plain entries; names are checked."""
    out = []
    for index, entry in enumerate(entries):
        entry = entry.strip()
        if not entry or entry.startswith("#"):
            continue
        name, sep, key = entry.partition(":")
        if not sep:
            name, key = None, entry
        elif not NAME_RE.match(name):
            raise KeyConfigError(
                f"{where} entry {index + 1}: the name before ':' must be 1-64 letters, digits,"
                " '_', '.' or '-' (plain keys cannot contain ':')"
            )
        if not key.strip() or any(c.isspace() for c in key.strip()):
            raise KeyConfigError(f"{where} entry {index + 1}: the key is empty or has spaces")
        out.append((name, key.strip()))
    return out


class KeyRing:
    """The configured keys; :meth:`reload` re-reads the key file (one atomic swap)."""

    def __init__(
        self,
        secret: bytes,
        api_keys: list[str],
        admin_keys: list[str],
        keys_file: Path | None = None,
    ):
        self.secret = secret
        self.enabled = bool(api_keys or admin_keys or keys_file)
        self._static = parse_entries(api_keys, "RENDER_API_KEYS")
        self._admin = parse_entries(admin_keys, "RENDER_ADMIN_KEYS")
        self.keys_file = keys_file
        self._entries: list[tuple[bytes, Principal]] = []
        self.reload()

    def _read_file(self) -> list[tuple[str | None, str]]:
        if self.keys_file is None:
            return []
        try:
            lines = self.keys_file.read_text().splitlines()
        except OSError as exc:
            raise KeyConfigError(f"RENDER_API_KEYS_FILE cannot be read: {exc.strerror}") from None
        return parse_entries(lines, "RENDER_API_KEYS_FILE")

    def reload(self) -> int:
        """(Re-)reads the key file; keeps the previous keys and raises when it is unusable.

        Requests already authenticated are unaffected; the next ones see the new keys.
        Returns the number of keys now configured.
        """
        entries: list[tuple[bytes, Principal]] = []
        seen: set[str] = set()
        given = [(n, k, False) for n, k in self._static + self._read_file()]
        given += [(n, k, True) for n, k in self._admin]
        for name, key, admin in given:
            owner = owner_hash(self.secret, key)
            if owner in seen:
                raise KeyConfigError(f"the key named {name or owner[:8]!r} is configured twice")
            seen.add(owner)
            principal = Principal(name or f"key-{owner[:8]}", owner, admin)
            entries.append((key.encode(), principal))
        self._entries = entries  # one assignment: in-flight lookups see old or new, whole
        return len(entries)

    def authenticate(self, token: str) -> Principal | None:
        """The principal whose key is ``token`` (every key compared in constant time)."""
        supplied = token.encode()
        found = None
        for key, principal in self._entries:
            if hmac.compare_digest(supplied, key) and supplied:
                found = principal
        return found

    def principals(self) -> list[Principal]:
        return [principal for _, principal in self._entries]
