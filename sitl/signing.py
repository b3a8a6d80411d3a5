"""MAVLink 2 signing on the simulated vehicle, as ArduPilot's GCS_Signing has it.

SETUP_SIGNING stores the key (kept across reboots; refused while armed: "ERROR: Won't setup
signing when armed"; an all-zero key and timestamp turn signing off).  From then on the vehicle
signs every frame it sends and takes only correctly signed frames, RADIO_STATUS and RADIO
excepted (a radio's own, unsigned); pymavlink's signing checks signatures and timestamps by the
same rules as the C library ArduPilot uses.  ArduPilot also takes unsigned frames on its channel
0 (USB on a flight controller, held to be secure); the simulated vehicle's one link is a radio,
so it takes none.  A mixin of :class:`sitl.vehicle.SimVehicle`.
"""

from __future__ import annotations

from wire.signing import ACCEPT_UNSIGNED, signing_timestamp


class Signing:
    signing_key: bytes | None = None

    def _setup_signing(self, m) -> None:
        if self.armed:
            self.statustext("ERROR: Won't setup signing when armed", 4)
            return
        key = bytes(m.secret_key)
        self.signing_key = key if any(key) or m.initial_timestamp else None
        self._apply_signing(int(m.initial_timestamp))

    def _apply_signing(self, initial_timestamp: int = 0) -> None:
        for mav, outgoing in ((self.mav, True), (self.in_mav, False)):
            s = mav.signing
            if self.signing_key is None:
                s.secret_key, s.sign_outgoing, s.allow_unsigned_callback = None, False, None
                continue
            s.secret_key, s.sign_outgoing, s.link_id = self.signing_key, outgoing, 0
            s.timestamp = max(s.timestamp, initial_timestamp, signing_timestamp())
            s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in ACCEPT_UNSIGNED

    def signing_stats(self) -> dict:
        s = self.in_mav.signing
        return {"signing": self.signing_key is not None, "good": s.goodsig_count, "bad": s.badsig_count,
                "rejected": s.reject_count}
