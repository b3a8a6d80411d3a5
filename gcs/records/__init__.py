"""The records room: what a flight leaves behind -- its logs, the report, the simulators' ground
truth, the cameras' pictures matched and tagged, the contact sheet.
"""
