"""``python -m servelib``: the ``servelib`` command (:func:`servelib.cli.main`)."""

from servelib.cli import main

raise SystemExit(main())
