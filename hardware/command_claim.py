"""One commander per arm: a zenoh liveliness token held by the process that may command it.

The arm takes joint commands from whoever publishes on its command key; the mock does, and a real arm's
bridge forwards whatever reaches it. Two runtimes streaming to one arm at once (two ``cautery move`` started
in two terminals) each seed their supervisor from a measured state they believe is at rest, and each
streams its own path: the arm follows both in turns until a guard trips. So a runtime that will command an
arm first *claims* it: it declares the liveliness token ``<ns>/commanders/pid<pid>-<host>-<zid>``, lets it reach
the network (``settle_s``), then asks which tokens are alive under ``<ns>/commanders``. Another one alive → the
claim is refused (its own token withdrawn) before anything is sent. Two claims made within ``settle_s`` of each
other each see the other and both are refused. A token dies with its process or its session (zenoh withdraws
it), so a killed runtime does not block the next one.

The question is asked on a zenoh *client* session of the node the arm's traffic goes through (the mock, the
arm's bridge): a peer there answers a client with every token it knows, but does not forward a peer's query to
its other peers — two runtimes that are both peers of the mock would not see each other's tokens.

It is cooperative: it keeps the runtimes of this project apart, not any other publisher (the real arm's
FRI accepts one client, and the supervisor's tracking check stops a motion the arm does not follow).
"""

from __future__ import annotations

import os
import re
import socket
import time
from typing import Any

from hardware.errors import HardwareError

__all__ = ["CommandClaim", "CommandClaimedError"]

_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")


class CommandClaimedError(HardwareError):
    """Another process holds the arm's command claim.

    Attributes: holders (the other tokens' keys).
    """

    def __init__(self, namespace: str, holders: list[str]) -> None:
        self.holders = list(holders)
        super().__init__(
            f"another runtime is commanding the arm {namespace!r}: {holders} (its liveliness token; one commander "
            "per arm) — wait for it to end, or stop it (cautery estop); nothing was sent"
        )


class CommandClaim:
    """The command claim of one arm on a zenoh session (see the module docstring); a context manager.

    Args:
        session: an open ``zenoh.Session``: the one that commands the arm; it holds the token.
        commanders_key: the arm's ``WireKeys.commanders``.
        query_session: where to ask which tokens are alive (a client of the arm's node; module docstring);
            None = ``session``.
        timeout_s: how long the liveliness query waits for answers [s], in (0, 10].
        settle_s: how long the token is given to reach the network before the query [s], in [0, 1].
    """

    def __init__(
        self,
        session: Any,
        commanders_key: str,
        query_session: Any = None,
        timeout_s: float = 0.5,
        settle_s: float = 0.05,
    ) -> None:
        def real(v: object) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool)

        if not (real(timeout_s) and 0.0 < timeout_s <= 10.0):
            raise HardwareError(f"CommandClaim timeout_s must be in (0, 10] s, got {timeout_s!r}")
        if not (real(settle_s) and 0.0 <= settle_s <= 1.0):
            raise HardwareError(f"CommandClaim settle_s must be in [0, 1] s, got {settle_s!r}")
        self._session = session
        self._query = query_session if query_session is not None else session
        self._settle = float(settle_s)
        self._root = commanders_key.rstrip("/")
        zid = str(session.info.zid())
        owner = _UNSAFE.sub("_", f"pid{os.getpid()}-{socket.gethostname()}-{zid[:8]}")
        self.key = f"{self._root}/{owner}"
        """This process's token key."""
        self._timeout = float(timeout_s)
        self._token: Any = None

    @property
    def held(self) -> bool:
        return self._token is not None

    def others(self) -> list[str]:
        """The keys of the other live tokens under the arm's commanders key (sorted)."""
        try:
            replies = self._query.liveliness().get(f"{self._root}/*", timeout=self._timeout)
            keys = {str(r.ok.key_expr) for r in replies if r.ok is not None}
        except Exception as e:  # zenoh.ZError: a session that closed meanwhile
            raise HardwareError(f"cannot ask zenoh for the arm's commanders under {self._root!r}: {e}") from e
        return sorted(k for k in keys if k != self.key)

    def claim(self) -> None:
        """Hold the claim, or raise :class:`CommandClaimedError` naming the other holders (nothing held then).

        Raises:
            CommandClaimedError: another process holds it.
            HardwareError: zenoh refused the token or the query (fail closed: not held).
        """
        if self._token is not None:
            return
        try:
            self._token = self._session.liveliness().declare_token(self.key)
        except Exception as e:  # zenoh.ZError
            raise HardwareError(f"cannot declare the arm's command claim {self.key!r}: {e}") from e
        try:
            time.sleep(self._settle)  # our token out first: two claims at once see each other
            holders = self.others()
        except BaseException:
            self.release()
            raise
        if holders:
            self.release()
            raise CommandClaimedError(self._root.rsplit("/commanders", 1)[0], holders)

    def release(self) -> None:
        """Withdraw the token (idempotent; never raises)."""
        token, self._token = self._token, None
        if token is not None:
            try:
                token.undeclare()
            except Exception:  # noqa: BLE001, S110 - a closed session has withdrawn it already
                pass

    def __enter__(self) -> CommandClaim:
        self.claim()
        return self

    def __exit__(self, *_: object) -> None:
        self.release()
