"""``python -m sim``: the simulator service (see sim/service.py)."""

from sim.service import main

if __name__ == "__main__":
    raise SystemExit(main())
