"""``scripts/keys``: make, list and rotate the Ed25519 keys of run.security: signed.

    scripts/keys init KEYSTORE [PARTY ...] [--scenario S.yaml] [--replace]
    scripts/keys list KEYSTORE

``init`` makes a key pair for each party without one: the parties named, and with
``--scenario`` every node that scenario plans (its TSO, DSO, EV hosts and, for --mode train, the
trainer) and the operator. ``--replace`` rotates the named parties' keys (give every machine the
new ``public/`` folder, and each its own new private key). A local ``scripts/run`` needs none
of this: the launcher makes a keystore in the run folder.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tsodso_core.signing import OPERATOR, KeyStoreError, init_keystore, public_keys


def scenario_parties(scenario_path: str, mode: str) -> list[str]:
    """Every signing party a scenario's run plans (as the launcher would start them)."""
    from tsodso_bringup.plan import plan_nodes, signing_parties
    from tsodso_core.scenario import load_scenario

    scenario = load_scenario(scenario_path)
    specs = plan_nodes(scenario, Path("run"), Path("run/config.yaml"), mode, keystore="k")
    names = signing_parties(specs)
    external = [str(h) for h in scenario["run"]["external_hosts"]]
    return [*names, *external]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/keys", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    init = sub.add_parser("init", help="make the missing key pairs (or rotate with --replace)")
    init.add_argument("keystore", type=Path)
    init.add_argument("parties", nargs="*", help="node names, e.g. ev_host_home dso_node")
    init.add_argument("--scenario", help="also every party this scenario plans")
    init.add_argument("--mode", choices=("run", "train"), default="run")
    init.add_argument("--replace", action="store_true", help="new keys for the parties named")
    ls = sub.add_parser("list", help="the parties of a keystore, and whose private key is here")
    ls.add_argument("keystore", type=Path)
    args = ap.parse_args(argv)
    try:
        if args.cmd == "list":
            for party in public_keys(args.keystore):
                here = (args.keystore / "private" / f"{party}.pem").is_file()
                print(f"{party}\t{'private key here' if here else 'public only'}")
            return 0
        parties = list(args.parties)
        if args.scenario:
            parties += scenario_parties(args.scenario, args.mode)
        if not parties:
            parties = [OPERATOR]
        made = init_keystore(args.keystore, parties, replace=args.replace)
    except (KeyStoreError, ValueError) as exc:
        print(f"keys: error: {exc}", file=sys.stderr)
        return 2
    kept = [p for p in dict.fromkeys(parties) if p not in made]
    print(f"keys: {args.keystore}: made {len(made)} key pair(s) {made}; kept {len(kept)}")
    print(
        f"keys: give every machine {args.keystore}/public/ and each only its own "
        f"{args.keystore}/private/<party>.pem (mode 0600)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
