"""Every exit code of ``formation-gcs``, in one place: the CLI's help lists :data:`EXIT_CODES`,
the runner, the TUI and the rehearsal return these names.

A run that leaves any vehicle armed (or whose disarm it could not confirm) never exits 0:
:data:`EXIT_LEFT_ARMED` wins over every flight outcome, because it is the one a crew must act
on before walking up to the aircraft.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_BAD_INPUT = 2           # a mission, fleet file, option or input that cannot be used
EXIT_INFEASIBLE = 3          # no plan meets the constraints (or the return proof, or a required coverage, refuses it)
EXIT_ABORTED = 4             # the flight aborted (or crashed); the GCS's vehicles ended disarmed
EXIT_PREFLIGHT = 5           # preflight refused: nothing armed
EXIT_REHEARSAL_FAILED = 6    # a rehearsal had a failed run
EXIT_LEFT_ARMED = 7          # the run ended with a vehicle armed or not confirmed disarmed
EXIT_SIGINT, EXIT_SIGTERM = 130, 143  # left at once on a second signal (128 + signal number)
EXIT_GCS_DIED = 137          # run --fast --gcs-dies-at: cut off as a killed GCS is (128 + SIGKILL)

EXIT_CODES: dict[int, str] = {
    EXIT_OK: "success (a flight: completed, every vehicle landed and disarmed)",
    EXIT_BAD_INPUT: "bad input (mission, fleet file, arguments)",
    EXIT_INFEASIBLE: "plan infeasible, return not proven, or a surface below its required coverage",
    EXIT_ABORTED: "mission aborted or a vehicle crashed; every vehicle the GCS brought down is disarmed "
                  "(one left to its pilot may still fly)",
    EXIT_PREFLIGHT: "preflight refused; nothing armed",
    EXIT_REHEARSAL_FAILED: "rehearsal: at least one run failed",
    EXIT_LEFT_ARMED: "a vehicle was left armed (or its disarm is not confirmed): make it safe first",
    EXIT_SIGINT: "left at once on a second Ctrl-C (each vehicle's own failsafe takes over)",
    EXIT_SIGTERM: "left at once on a second SIGTERM",
    EXIT_GCS_DIED: "run --fast --gcs-dies-at: the GCS was cut off as a killed one is; the vehicles flew on "
                   "under their own failsafes (as a shell reports a SIGKILLed process)",
}


def exit_codes_text() -> str:
    """The exit codes as lines for a command's help."""
    return "\n".join(f"  {code:>3}  {what}" for code, what in EXIT_CODES.items())


__all__ = ["EXIT_ABORTED", "EXIT_BAD_INPUT", "EXIT_CODES", "EXIT_GCS_DIED", "EXIT_INFEASIBLE", "EXIT_LEFT_ARMED", "EXIT_OK",
           "EXIT_PREFLIGHT", "EXIT_REHEARSAL_FAILED", "EXIT_SIGINT", "EXIT_SIGTERM", "exit_codes_text"]
