"""Who may let the arm move from the command line: a person at a terminal, typing a word — or the mock cell.

- :func:`stdin_is_terminal`: a real cell's confirmations must come from a terminal, not a pipe or a script
  (``echo move | cautery trial`` would confirm a plan no one has seen).
- :func:`~runtime.endpoint_scope.non_loopback_endpoints`: ``--yes`` (no confirmation) is for the mock cell,
  which runs on this machine; a "sim" cell file whose zenoh endpoints leave the machine could reach a real
  arm's bridge, so ``--yes`` is refused for it.
- :func:`typed_confirmation`: True only when the answer is the word typed out; end of input declines.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from runtime.endpoint_scope import is_loopback_endpoint, non_loopback_endpoints
from runtime.trial.operator_console import is_word

__all__ = ["stdin_is_terminal", "is_loopback_endpoint", "non_loopback_endpoints", "typed_confirmation"]


def stdin_is_terminal() -> bool:
    """True when standard input is an interactive terminal (False for a pipe, a file, a closed stdin)."""
    try:
        return sys.stdin is not None and sys.stdin.isatty()
    except (ValueError, OSError):  # closed or detached stdin
        return False


def typed_confirmation(ask: Callable[[str], str], prompt: str, word: str) -> bool:
    """Ask ``prompt``; True only when the answer is ``word`` (case and surrounding space ignored).

    End of input (Ctrl-D, a closed stdin) declines. ``KeyboardInterrupt`` passes through (the caller aborts).
    """
    try:
        answer = ask(prompt)
    except EOFError:
        return False
    return is_word(str(answer), word.lower())
