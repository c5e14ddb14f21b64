"""``python -m formation_mpc ...``: the same command line as ``formation-mpc ...``."""

from formation_mpc.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
