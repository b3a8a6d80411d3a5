"""MAVLink on the wire, shared by the GCS (``gcs``) and the simulated vehicles (``sitl``):
frames re-addressed and re-framed between MAVLink 1 and 2 with pymavlink, and ArduCopter's facts
as its link shows them (:mod:`wire.ardupilot`).  Imports neither."""
