"""The flight room: one flight's logic on a fleet link -- preflight, the executor and its mission
clock, the safety rules, the abort and return, fences, the brake hover, touchdowns and the cameras.
"""
