"""``python -m launch ...``: the ``ddfg`` command."""

from launch.cli import main

main()
