"""Teaching: the paper's speech-command interaction (Table 1) as a state machine, and its front ends.

:mod:`.phrases` the commands; :mod:`.session` the state machine; :mod:`.capture` one
keyframe (arm + camera + perception); :mod:`.store` the SQLite session store;
:mod:`.trial` executing and monitoring a learned skill; :mod:`.speech` and
:mod:`.audio` spoken commands (pocketsphinx); :mod:`.voice` spoken feedback;
:mod:`.frontend` the terminal / script front end on the simulator; :mod:`.commands`
the ``keylfd teach`` and ``keylfd sessions`` sub-commands.
"""
