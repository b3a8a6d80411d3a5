"""The RTK room: RTCM 3 corrections from a source, checked, counted and handed to every vehicle.
"""
