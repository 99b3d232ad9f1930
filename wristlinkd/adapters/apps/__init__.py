"""Adapters for sensor-streaming apps that already exist (watch-protocol.md section 8).

* :mod:`.sensorserver`: SensorServer (Android); the phone is the WebSocket
  server, the daemon dials out.
* :mod:`.sensorlogger`: Sensor Logger's HTTP push (iOS, Android, and the
  route for Apple Watch / Wear OS wrist motion), a decoder for the HTTP
  listener's app route.
* :mod:`.sensagram`: SensaGram's UDP JSON datagrams.

Each normalises units, axes and timestamp bases onto the conventions of
:mod:`wristlinkd.core.signals`. Modules here may share :mod:`.android`; they
import no other adapter but what the connectionless watch servers share
(:mod:`wristlinkd.adapters.connectionless`).
"""
