"""The Sphero bridge: real robots over Bluetooth LE, and emulated ones that speak the same bytes.

- :mod:`~swarm.bridge.inventory`: which Sphero is which robot id, and each one's calibration;
  the velocity <-> roll conversion.
- :mod:`~swarm.bridge.packets`: Sphero API v1 packets (our own codec).
- :mod:`~swarm.bridge.link`: spherov2 adapters with deadlines and a checksum gate (TCP, BLE).
- :mod:`~swarm.bridge.sphero`: one SPRK+ through spherov2.
- :mod:`~swarm.bridge.worker`: one robot's thread: connect, drive, watchdog, reconnect.
- :mod:`~swarm.bridge.emulator`: emulated Spheros behind spherov2's TCP adapter protocol.
- :mod:`~swarm.bridge.calibrate`: heading offset and speed gain, measured with the camera.

Process entry points: ``agents/bridge.py`` and ``agents/sphero_emulator.py``.
"""
