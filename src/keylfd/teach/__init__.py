"""Teaching: the paper's speech-command interaction (Table 1) as a state machine, and its front ends.

In the order a session uses them: :mod:`.phrases` the commands and :mod:`.states` the transitions
they make; :mod:`.session` the state machine on any ``keylfd.robot`` Robot and Camera;
:mod:`.capture` one keyframe (arm + camera + perception); :mod:`.store` (with :mod:`.store_schema`)
the SQLite session store; :mod:`.trial` executing and monitoring a learned skill ("try it");
:mod:`.names` the checks of teacher and skill names.  :mod:`.speech` holds spoken commands
(pocketsphinx) and spoken feedback; :mod:`.frontends` the terminal / script front end and the one
module that drives the simulator; :mod:`.web` the browser UI (viser).  The ``keylfd teach`` and
``keylfd sessions`` sub-commands are in :mod:`keylfd.cli.teach`.
"""
