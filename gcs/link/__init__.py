"""The link room: MAVSDK and the vehicles' own MAVLink (the only room that imports ``mavsdk``), the
fleet file, what the GCS knows of each vehicle, frames, signing keys and on-board logs.
"""
