"""External peer codes run beside the tetherlab methods (optional extra ``tetherlab[peers]``).

A peer is not one of the four methods: it is somebody else's program, fed the equivalent input
built from a :class:`~tetherlab.scenario.Scenario`, whose output is put into the common
:class:`~tetherlab.result.Result` so that the same comparison code scores it.

* :mod:`tetherlab.peers.moordyn_peer` — MoorDyn v2 (the ``moordyn`` package), the field's
  open lumped-mass mooring code, for the lines it can represent.
"""

from __future__ import annotations

from tetherlab.peers.moordyn_peer import moordyn_available, not_representable, run_moordyn

__all__ = ["moordyn_available", "not_representable", "run_moordyn"]
