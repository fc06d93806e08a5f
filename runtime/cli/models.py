"""``cautery models …``: verify, import, evaluate ONNX model stacks."""

from __future__ import annotations

import typer

app = typer.Typer(help="ONNX model stacks: verify, import, train, eval.", no_args_is_help=True)
