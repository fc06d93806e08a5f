"""One commander per arm: a zenoh liveliness token held by the process that may command it.

The arm takes joint commands from whoever publishes on its command key; the mock does, and a real arm's
bridge forwards whatever reaches it. Two runtimes streaming to one arm at once (two ``cautery move`` started
in two terminals) each seed their supervisor from a measured state they believe is at rest, and each
streams its own path: the arm follows both in turns until a guard trips. So a runtime that will command an
arm first *claims* it: it declares the liveliness token ``<ns>/commanders/pid<pid>-<host>-<zid>``, lets it reach
the network (``settle_s``), then asks which tokens are alive under ``<ns>/commanders``. Another one alive → the
claim is refused (its own token withdrawn) before anything is sent; an answer that does not list its own token
is refused too (whoever answered cannot see the tokens: another's absence would prove nothing). Two claims made
within ``settle_s`` of each other each see the other and both are refused. A token dies with its process or its
session (zenoh withdraws it), so a killed runtime does not block the next one — and a runtime stalled past
zenoh's lease loses its token the same way: a claim that is held keeps watching, and another token appearing
under the key (both came back) is reported (``on_conflict``; the cell latches its e-stop).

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
import threading
import time
from collections.abc import Callable
from typing import Any

from hardware.errors import HardwareError
from hardware.value_checks import real

__all__ = ["CommandClaim", "CommandClaimedError"]

_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
_PUT = "SampleKind.PUT"  # a token that appeared (DELETE: withdrawn)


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

    Held, it watches: another token that appears under the arm's commanders key while this one is held and
    stays (a second runtime that claimed while this process was stalled past zenoh's lease and its token
    withdrawn, then both came back) is reported to ``on_conflict`` with that token's key — the cell latches
    its e-stop. A token withdrawn within ``confirm_s`` (a refused claim) is not.

    Args:
        session: an open ``zenoh.Session``: the one that commands the arm; it holds the token.
        commanders_key: the arm's ``WireKeys.commanders``.
        query_session: where to ask which tokens are alive and to watch for new ones (a client of the arm's
            node; module docstring); None = ``session``.
        owns_query: close ``query_session`` when the claim is released (the cell opened it for the claim).
        timeout_s: how long the liveliness query waits for answers [s], in (0, 10].
        settle_s: how long the token is given to reach the network before the query [s], in [0, 1].
        confirm_s: how long another token must stay alive to be a conflict [s], in (settle_s + timeout_s,
            60]: a second runtime's claim attempt, refused because this one holds the arm, withdraws its token
            within settle_s + timeout_s — it must not stop this one.
        on_conflict: called (from a timer thread) with the key of another token still alive ``confirm_s``
            after it appeared while the claim is held; it must not block.
    """

    def __init__(
        self,
        session: Any,
        commanders_key: str,
        query_session: Any = None,
        *,
        owns_query: bool = False,
        timeout_s: float = 0.5,
        settle_s: float = 0.2,
        confirm_s: float = 2.0,
        on_conflict: Callable[[str], None] | None = None,
    ) -> None:
        timeout_s = real("CommandClaim timeout_s", timeout_s, "s", low=0.0, high=10.0, low_open=True)
        settle_s = real("CommandClaim settle_s", settle_s, "s", low=0.0, high=1.0)
        # a refused claimant withdraws its token within settle_s + timeout_s: a conflict must outlast that
        confirm_s = real("CommandClaim confirm_s", confirm_s, "s", low=settle_s + timeout_s, high=60.0, low_open=True)
        self._session = session
        self._query: Any = query_session if query_session is not None else session
        self._owns_query = bool(owns_query) and query_session is not None
        self._settle = float(settle_s)
        self._on_conflict = on_conflict
        self._root = commanders_key.rstrip("/")
        zid = str(session.info.zid())
        owner = _UNSAFE.sub("_", f"pid{os.getpid()}-{socket.gethostname()}-{zid[:8]}")
        self.key = f"{self._root}/{owner}"
        """This process's token key."""
        self._timeout = float(timeout_s)
        self._token: Any = None
        self._watch: Any = None
        self._lock = threading.Lock()
        self._conflicts: list[str] = []
        self._pending: dict[str, threading.Timer] = {}
        self._confirm = float(confirm_s)

    @property
    def held(self) -> bool:
        return self._token is not None

    @property
    def conflicts(self) -> tuple[str, ...]:
        """The keys of other tokens that appeared while the claim was held (each reported once)."""
        with self._lock:
            return tuple(self._conflicts)

    def alive(self) -> list[str]:
        """The keys of every live token under the arm's commanders key, this one's included (sorted).

        Raises:
            HardwareError: the query failed (a closed session).
        """
        if self._query is None:
            raise HardwareError(f"the arm's command claim {self.key!r} was released with its query session")
        try:
            replies = self._query.liveliness().get(f"{self._root}/*", timeout=self._timeout)
            keys = {str(r.ok.key_expr) for r in replies if r.ok is not None}
        except Exception as e:  # zenoh.ZError: a session that closed meanwhile
            raise HardwareError(f"cannot ask zenoh for the arm's commanders under {self._root!r}: {e}") from e
        return sorted(keys)

    def others(self) -> list[str]:
        """The keys of the other live tokens under the arm's commanders key (sorted)."""
        return [k for k in self.alive() if k != self.key]

    def claim(self) -> None:
        """Hold the claim, or raise naming why not (nothing held then).

        Raises:
            CommandClaimedError: another process holds it.
            HardwareError: zenoh refused the token, the query or the watch, or the answer did not list this
                claim's own token — whoever answered cannot see the tokens, so another's absence proves
                nothing (fail closed).
        """
        if self._token is not None:
            return
        try:
            self._token = self._session.liveliness().declare_token(self.key)
        except Exception as e:  # zenoh.ZError
            self.release()
            raise HardwareError(f"cannot declare the arm's command claim {self.key!r}: {e}") from e
        try:
            time.sleep(self._settle)  # our token out first: two claims at once see each other
            keys = self.alive()
            if self.key not in keys:
                raise HardwareError(
                    f"cannot confirm the arm's command claim: the liveliness answer under {self._root!r} did not "
                    f"list this claim's own token {self.key!r} (found {keys}) — a view that misses it could miss "
                    "another runtime's; nothing was sent"
                )
            holders = [k for k in keys if k != self.key]
            if holders:
                raise CommandClaimedError(self._root.rsplit("/commanders", 1)[0], holders)
            if self._on_conflict is not None:
                self._watch = self._query.liveliness().declare_subscriber(f"{self._root}/*", self._seen)
        except BaseException as e:
            self.release()
            if isinstance(e, HardwareError) or not isinstance(e, Exception):
                raise
            raise HardwareError(f"cannot watch the arm's commanders under {self._root!r}: {e}") from e

    def _seen(self, sample: Any) -> None:
        """A liveliness change under the commanders key (zenoh's thread). Another token that is still alive
        ``confirm_s`` after it appeared is a conflict; one withdrawn before (a second runtime's claim, refused
        because this one holds the arm) is not — it must not e-stop the runtime it was refused for."""
        key = str(sample.key_expr)
        if key == self.key or self._token is None:
            return
        with self._lock:
            if str(sample.kind) != _PUT:  # withdrawn: whatever was pending for it is moot
                pending = self._pending.pop(key, None)
                if pending is not None:
                    pending.cancel()
                return
            if key in self._conflicts or key in self._pending:
                return
            timer = threading.Timer(self._confirm, self._confirm_conflict, args=(key,))
            timer.daemon = True
            timer.name = "command-claim-watch"
            self._pending[key] = timer
        timer.start()

    def _confirm_conflict(self, key: str) -> None:
        with self._lock:
            if self._pending.pop(key, None) is None or self._token is None:
                return  # withdrawn meanwhile, or the claim released
            self._conflicts.append(key)
        callback = self._on_conflict
        if callback is not None:
            try:
                callback(key)
            except Exception:  # noqa: BLE001, S110 - a timer thread must not raise; the key is recorded
                pass

    def release(self) -> None:
        """Withdraw the token and the watch, and close the query session if this claim owns it (idempotent;
        never raises)."""
        with self._lock:
            pending, self._pending = list(self._pending.values()), {}
        for timer in pending:
            timer.cancel()
        watch, self._watch = self._watch, None
        token, self._token = self._token, None
        for handle in (watch, token):
            if handle is not None:
                try:
                    handle.undeclare()
                except Exception:  # noqa: BLE001, S110 - a closed session has withdrawn it already
                    pass
        if self._owns_query and self._query is not None:
            query, self._query = self._query, None
            try:
                query.close()
            except Exception:  # noqa: BLE001, S110
                pass

    def __enter__(self) -> CommandClaim:
        self.claim()
        return self

    def __exit__(self, *_: object) -> None:
        self.release()
