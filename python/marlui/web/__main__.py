"""``python -m marlui.web``: the web UI server (see :mod:`marlui.web`)."""

from marlui.web import main

raise SystemExit(main())
