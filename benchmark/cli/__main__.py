"""``python -m benchmark.cli``: the ``recallgrid`` command."""

from benchmark.cli import main

raise SystemExit(main())
