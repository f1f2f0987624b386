"""``python3 -m orchestrator`` is ``macfsi``."""

from orchestrator.workflows.cli import main

raise SystemExit(main())
