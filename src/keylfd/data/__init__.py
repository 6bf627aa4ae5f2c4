"""Keyframe demonstrations and their files.

:mod:`.demonstration` ``Keyframe``, ``Demonstration``, ``DemoSet`` (saved as JSON + ``.npz``);
:mod:`.container` the one file format behind every saved object (a manifest, arrays, a digest,
written atomically); :mod:`.synthetic` demonstrations made up for tests and examples.
"""

from keylfd.data.demonstration import DemoSet, Demonstration, Keyframe

__all__ = ["DemoSet", "Demonstration", "Keyframe"]
