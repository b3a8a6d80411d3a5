"""``formation-gcs keys new --fleet F [--replace]``: a MAVLink 2 signing key per vehicle of a
fleet file, each in a file only its owner may read (:mod:`gcs.link.signing_keys`).  The key is
written where the vehicle's ``key:`` says, else to ``keys/<name>.key`` beside the fleet file
(then the line to add is printed: the fleet file is not rewritten).  Keys are never printed,
only their fingerprints.  Exit 0, or 2 on bad input (a key already there without --replace)."""

from __future__ import annotations

from pathlib import Path

from .common import EXIT_OK, BadInput


def _cmd_keys_new(args) -> int:
    from ..link.fleet_file import load_fleet
    from ..link.signing_keys import KeyFileError, default_key_path, fingerprint, new_key_file

    path = Path(args.fleet)
    cfg = load_fleet(path, read_keys=False)  # the keys named need not exist yet
    base = path.resolve().parent
    plans = []
    for v in cfg.by_slot():
        target = v.key_path(base) or default_key_path(path, v.name)
        if target.exists() and not args.replace:
            raise BadInput(f"{target}: {v.name}'s key is already there (--replace to make a new one; the vehicle then "
                           "needs it installed by the next preflight)")
        plans.append((v, target))
    for v, target in plans:
        try:
            key = new_key_file(target, replace=args.replace)
        except (KeyFileError, OSError) as exc:
            raise BadInput(str(exc) if isinstance(exc, KeyFileError) else f"{target}: cannot be written ({exc.strerror})") from None
        shown = str(target.relative_to(base)) if target.is_relative_to(base) else str(target)
        line = f"{v.name}: {target} (owner-only, fingerprint {fingerprint(key)})"
        if v.mavlink_version == "1":
            line += "; its link is MAVLink 1, which cannot sign: it flies unsigned until it speaks MAVLink 2"
        print(line)
        if v.key is None:
            print(f"  add to {v.name} in {path}:  key: {shown}")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("keys", help="MAVLink 2 signing keys of the fleet's vehicles")
    verbs = p.add_subparsers(dest="verb", required=True)
    n = verbs.add_parser("new", help="a new secret signing key per vehicle (installed by the next preflight)")
    n.add_argument("--fleet", type=Path, required=True, help="fleet file")
    n.add_argument("--replace", action="store_true", help="replace keys that are already there")
    n.set_defaults(func=_cmd_keys_new)
