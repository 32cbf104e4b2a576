"""The live view: a run watched as it happens, in Foxglove, beside its MCAP log.

* :mod:`.address` -- ``HOST:PORT`` of ``--live`` (default ``127.0.0.1:8765``);
* :mod:`.server` -- the Foxglove WebSocket server (foxglove-sdk): the MCAP's topics and schemas
  (``/tdc_hil/tick``, ``/can/frames``) and the run's state (``/tdc_hil/state``), with the
  accounting of what each client was sent and what was dropped for it;
* :mod:`.process` -- ``python -m tdc_hil.logs.live``: that server in a process of its own, fed the
  MCAP writer's pipe records, so nothing of the publishing runs on the 1 kHz loop;
* :mod:`.feed` -- the loop's side: packs frames and ticks for that process and never waits for it
  (a full pipe drops the tick, counted);
* :mod:`.replay` -- ``tdc-hil replay LOG --live``: a recorded run at its original pace;
* :mod:`.client` -- a minimal ``foxglove.websocket.v1`` client (websockets), for a terminal, the
  tests and the benchmark;
* :mod:`.layout` -- the Foxglove layout shipped in ``configs/foxglove/``.

foxglove-sdk and websockets are the ``live`` extra (``pip install 'tdc-hil[live]'``); nothing here
imports them before it is used.
"""
