"""``python -m sb3_kwta ...``: see :mod:`sb3_kwta.paper.cli`."""

from sb3_kwta.paper.cli import main

if __name__ == "__main__":
    main()
