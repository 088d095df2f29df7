"""The console every command prints to (rich): a terminal's width, or 120 columns when the output
goes to a file or a pipe (where rich would assume 80 and cut the tables' ids and headers)."""

from __future__ import annotations

import os
import sys

from rich.console import Console

console = Console(width=None if sys.stdout.isatty() or "COLUMNS" in os.environ else 120)
