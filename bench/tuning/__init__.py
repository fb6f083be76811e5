"""Offline tuning of the TCU's gains on the plant emulator (``bench tune``).

The tuners drive the TCU's own controllers against the plant in process, so they need
both and live on the bench's side (the TCU is deployed without the plant):

* :mod:`.budget`: the one optimizer budget and differential-evolution run both use;
* :mod:`.pid`: the ``pid`` strategy's position and speed loops
  (``python -m bench.tuning.pid``);
* :mod:`.eso`: the IMSR extended state observer's gains (``python -m bench.tuning.eso``).
"""
