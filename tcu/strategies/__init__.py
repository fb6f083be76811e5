"""Shift control strategies: one controller object per phase.

* :mod:`.base`: the interface (:class:`~.base.PhaseController`, :class:`~.base.Strategy`);
* :mod:`.none`, :mod:`.pid`, :mod:`.imsr`: the three strategies;
* :mod:`.registry`: the strategies by name, and :func:`~.registry.make_strategy`.
"""
