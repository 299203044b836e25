"""``python -m servelib``: the ``servelib`` command (:func:`servelib.cli.main`)."""

from servelib.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
