"""``python -m sb3_kwta ...``: see :mod:`sb3_kwta.cli`."""

from sb3_kwta.cli import main

if __name__ == "__main__":
    main()
