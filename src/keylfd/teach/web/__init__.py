"""The browser teaching UI (``keylfd teach --web``, viser): the same Session as the terminal, on a page.

In the order a run uses them: :mod:`.command` the options and serving until Ctrl-C; :mod:`.app`
the app that wires the rest and runs its threads; :mod:`.gate` and :mod:`.serve` the address check,
the token gate and the viser server; :mod:`.teaching` the session, its store and what the page shows
of them; :mod:`.scene` the simulated World (through :mod:`keylfd.teach.frontends.simulation`);
:mod:`.mirror` that World drawn in the viser scene; :mod:`.panel` the controls; :mod:`.speech`
uploaded and push-to-talk spoken commands.  Importing this package imports none of them (the app
needs the 'web' and 'sim' extras).
"""
