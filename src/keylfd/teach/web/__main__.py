"""``python -m keylfd.teach.web DB [...]``: serve the teaching UI (:func:`keylfd.teach.web.command.main`)."""

from keylfd.teach.web.command import main

raise SystemExit(main())
