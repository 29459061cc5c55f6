"""``python -m mtcontrol``: the command line (see :mod:`mtcontrol.cli`)."""

from .cli import main

raise SystemExit(main())
