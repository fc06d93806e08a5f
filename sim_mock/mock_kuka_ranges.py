"""Bounds of the mock KUKA's settings that ``cautery sim kuka`` takes as options (a module of its own: the CLI
checks them without importing the mock, its Pinocchio model and its message types)."""

from __future__ import annotations

__all__ = ["MOCK_ESU_COMMAND_TIMEOUT", "MOCK_ESU_RANGES", "MOCK_KUKA_RANGES"]

MOCK_KUKA_RANGES: dict[str, tuple[float, float]] = {"rate_hz": (100.0, 1000.0), "command_timeout": (0.005, 10.0)}
"""Setting → (lowest, highest): ``rate_hz`` the simulation and state rate [Hz] (FRI send periods 1–10 ms),
``command_timeout`` the command watchdog [s]."""

MOCK_ESU_RANGES: dict[str, tuple[float, float]] = {"command_timeout": (0.05, 5.0)}
MOCK_ESU_COMMAND_TIMEOUT = 0.25
"""[s] The mock unit's default watchdog: the runtime's cautery lease (``hardware.zenoh_cautery.ZenohCautery``
``lease_s``), so a runtime that dies energising leaves the output on no longer than a stalled one would."""
"""The mock electrosurgical unit's, as :class:`sim_mock.mock_esu.MockEsuConfig` checks them: ``command_timeout``
its watchdog [s]."""
