"""Allow ``python -m toolkit`` as an alias of the ``sacpid`` command."""

from toolkit.cli import main

raise SystemExit(main())
