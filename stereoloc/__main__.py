"""``python -m stereoloc``: the command line (:mod:`stereoloc.cli.main`)."""
from .cli.main import main

raise SystemExit(main())
