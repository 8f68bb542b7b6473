"""``python -m vsa``: the command line, :func:`vsa.cli.main`."""
from vsa.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
