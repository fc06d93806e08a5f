"""The lifecycle every piece of hardware shares: connect, use, disconnect, as a context manager."""

from __future__ import annotations

from types import TracebackType
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:  # typing.Self is 3.11+; the annotations are never evaluated (postponed)
    from typing_extensions import Self

__all__ = ["Device", "DeviceContext"]


@runtime_checkable
class Device(Protocol):
    """A piece of hardware with an explicit lifecycle.

    ``connect`` acquires the device (opens the pipeline, the zenoh session, the IO line) and must be
    idempotent; ``disconnect`` releases it, leaves the device safe (cautery off, no command stream) and
    must never raise; ``is_connected`` tells which of the two happened last.
    """

    def connect(self) -> None: ...

    def disconnect(self) -> None: ...

    @property
    def is_connected(self) -> bool: ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class DeviceContext:
    """Mixin giving a :class:`Device` its context-manager behaviour from ``connect``/``disconnect``."""

    def connect(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def disconnect(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()
