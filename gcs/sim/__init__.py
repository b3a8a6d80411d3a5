"""The sim room: the GCS's only door to the simulator (:mod:`sitl`): where a simulated or SITL
fleet starts, and what the front ends and runs need of the simulator.
"""
