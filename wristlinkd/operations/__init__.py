"""Vehicle operations without I/O: events and literal times in, intents out.

Nothing here reads a clock, a socket or a task: the vehicle link
(:mod:`wristlinkd.adapters.vehicle`) decodes what the autopilot sends into
the small messages of :mod:`~wristlinkd.operations.messages`, feeds them in
with the loop's time, and carries out what comes back.
"""
