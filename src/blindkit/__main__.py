"""``python -m blindkit`` is the ``blindkit`` command."""

from blindkit.cli import main

raise SystemExit(main())
