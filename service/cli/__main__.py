"""``python -m service.cli``: the `railquake` command line."""

from service.cli.app import main

main()
