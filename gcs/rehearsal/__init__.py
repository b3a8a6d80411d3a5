"""The rehearsal room: N simulated flights of one approved plan judged on ground truth, whether a
plan was rehearsed, and the rehearsal's figures.
"""
