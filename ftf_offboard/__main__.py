"""``python -m ftf_offboard …``: the ``ftf-offboard`` command without installing the package."""

from ftf_offboard.cli import main

raise SystemExit(main())
