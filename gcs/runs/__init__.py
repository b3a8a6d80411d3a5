"""The runs room: one flight end to end for the front ends -- the headless runner's flight, the
operator's steps (TUI), what the runner prints, the flight's own event-loop thread.
"""
