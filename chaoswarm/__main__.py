"""``python -m chaoswarm`` runs the CLI."""

from chaoswarm.app.cli import main

raise SystemExit(main())
