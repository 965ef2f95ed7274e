"""``python -m dsmp``: the same as the ``dsmp`` command."""

from dsmp.cli import main

main()
