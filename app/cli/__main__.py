"""``python -m app.cli ...``: the same as the ``dvs`` console script."""

from app.cli import main

raise SystemExit(main())
