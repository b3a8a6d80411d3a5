"""What the front ends and the runs use of the simulator (:mod:`sitl`), by the simulator's own
names: the day's conditions, GNSS classes, fault specs, the simulated and SITL fleets.  The sim
room is the only part of the GCS that imports :mod:`sitl` (tests/test_layers.py holds it)."""

from __future__ import annotations

from sitl.conditions import Conditions, ConditionsError
from sitl.faults import BASE, Fault, FaultSpecError, check_base_faults, check_fault_vehicles, parse_fault
from sitl.fleet import ArduPilotFleet, SimFleet, find_arducopter, parse_refusals
from sitl.gnss import GNSS_CLASSES

__all__ = ["ArduPilotFleet", "BASE", "Conditions", "ConditionsError", "Fault", "FaultSpecError", "GNSS_CLASSES",
           "SimFleet", "check_base_faults", "check_fault_vehicles", "find_arducopter", "parse_fault", "parse_refusals"]
