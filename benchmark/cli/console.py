"""The console every command prints to (rich)."""

from __future__ import annotations

from rich.console import Console

console = Console()
