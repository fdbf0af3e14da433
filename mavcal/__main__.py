"""``python -m mavcal``: the same command line as the ``mavcal`` script."""

from .cli import main

main()
