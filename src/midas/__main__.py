"""Allows `python -m midas ...` and `torchrun -m midas ...`."""

from midas.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
