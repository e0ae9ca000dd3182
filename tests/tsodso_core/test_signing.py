"""Ed25519 signing of the graph's messages (tsodso_core.signing, tsodso_core.signed).

The keystore's keys and modes, each rejection cause of a verifier, digests that agree between a
sender's numpy arrays and a receiver's message sequences, and the clear errors of a missing,
too open or mismatched key.
"""

from __future__ import annotations

import array
import os
import stat
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tsodso_core.signed import DISPATCH, dispatch_digest, envelope_of, seal
from tsodso_core.signing import (
    DIGEST_MISMATCH,
    OTHER_RUN,
    UNKNOWN_SENDER,
    UNSIGNED,
    WRONG_KEY,
    Envelope,
    KeyStoreError,
    Signer,
    Verifier,
    init_keystore,
    load_party,
    new_run_id,
    payload_digest,
)

pytestmark = pytest.mark.fast
PARTIES = ["dso_node", "ev_host_home", "ev_host_office"]


@pytest.fixture
def keystore(tmp_path: Path) -> Path:
    init_keystore(tmp_path / "keys", PARTIES)
    return tmp_path / "keys"


def test_init_makes_private_keys_0600_keeps_them_and_rotates_on_replace(keystore: Path) -> None:
    for party in PARTIES:
        mode = stat.S_IMODE((keystore / "private" / f"{party}.pem").stat().st_mode)
        assert mode == 0o600 and (keystore / "public" / f"{party}.pub").is_file()
    assert stat.S_IMODE((keystore / "private").stat().st_mode) == 0o700
    before = (keystore / "public" / "dso_node.pub").read_bytes()
    assert init_keystore(keystore, PARTIES) == []  # nothing new
    assert init_keystore(keystore, ["dso_node"], replace=True) == ["dso_node"]
    assert (keystore / "public" / "dso_node.pub").read_bytes() != before
    assert (keystore / "public" / "ev_host_home.pub").is_file()
    # A machine's keystore holds others' public keys only: init never replaces those.
    (keystore / "private" / "ev_host_office.pem").unlink()
    office = (keystore / "public" / "ev_host_office.pub").read_bytes()
    assert init_keystore(keystore, ["ev_host_office"]) == []
    assert (keystore / "public" / "ev_host_office.pub").read_bytes() == office


def test_a_signature_verifies_and_each_tampering_has_its_cause(keystore: Path) -> None:
    host = Signer.from_keystore(keystore, "ev_host_home")
    other = Signer.from_keystore(keystore, "ev_host_office")
    verifier = Verifier.from_keystore(keystore)
    run, digest = new_run_id(), payload_digest([("f", [1.0, 2.0]), ("s", "x")])
    env = host.envelope(DISPATCH, run, 7, digest)
    assert verifier.check(env, digest, run) == ""
    assert verifier.check(env, digest, ["old", run]) == ""  # one of several open runs
    forged = Envelope(
        DISPATCH, run, 7, "ev_host_home", digest, other.sign(DISPATCH, run, 7, digest)
    )
    cases = {
        UNSIGNED: (Envelope(DISPATCH, run, 7, "ev_host_home", digest, ""), digest, run),
        DIGEST_MISMATCH: (env, payload_digest([("f", [1.0, 2.5]), ("s", "x")]), run),
        WRONG_KEY: (forged, digest, run),
        UNKNOWN_SENDER: (Envelope(DISPATCH, run, 7, "rogue", digest, env.signature), digest, run),
        OTHER_RUN: (env, digest, new_run_id()),
    }
    for cause, (e, d, r) in cases.items():
        assert verifier.check(e, d, r) == cause, cause
    # The signature covers the sequence and the kind too, not only the payload.
    moved = Envelope(DISPATCH, run, 8, "ev_host_home", digest, env.signature)
    assert verifier.check(moved, digest, run) == WRONG_KEY
    kind = Envelope("reserve_offer", run, 7, "ev_host_home", digest, env.signature)
    assert verifier.check(kind, digest, run) == WRONG_KEY


def test_digests_agree_across_numpy_lists_and_message_arrays() -> None:
    a = payload_digest([("f", np.array([0.1, -2.0])), ("i", np.array([3, 4], dtype=np.uint32))])
    b = payload_digest([("f", array.array("d", [0.1, -2.0])), ("i", [3, 4])])
    assert a == b
    assert a != payload_digest([("f", [0.1, -2.0]), ("i", [3, 5])])
    assert a != payload_digest([("f", [0.1]), ("f", [-2.0]), ("i", [3, 4])])  # framing
    assert payload_digest([("S", ["ab", "c"])]) != payload_digest([("S", ["a", "bc"])])


def test_a_sealed_dispatch_verifies_for_its_host_and_tick(keystore: Path) -> None:
    n = 3
    stamp = SimpleNamespace(sec=1481068800, nanosec=0)
    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=stamp),
        tick=4,
        host="ev_host_home",
        policy_sha256="ab" * 32,
        ev_id=["ev0", "ev1", "ev2"],
        bus=np.array([13] * n),
        connected=np.array([True, False, True]),
        p_kw=np.array([1.5, 0.0, -3.0]),
        q_kvar=np.zeros(n),
        fr_kw=np.zeros(n),
        fr_scheduled_kw=np.zeros(n),
        energy_kwh=np.array([20.0, 30.0, 40.0]),
        run_id="",
        payload_sha256="",
        signature="",
    )
    run = new_run_id()
    seal(msg, Signer.from_keystore(keystore, "ev_host_home"), DISPATCH, run, 4)
    verifier = Verifier.from_keystore(keystore)
    env = envelope_of(msg, DISPATCH, msg.tick, msg.host)
    assert verifier.check(env, dispatch_digest(msg), run) == ""
    msg.p_kw = np.array([1.5, 0.0, -7.0])  # a changed payload no longer matches
    assert verifier.check(env, dispatch_digest(msg), run) == DIGEST_MISMATCH


def test_missing_open_or_mismatched_keys_fail_with_one_clear_error(keystore: Path) -> None:
    with pytest.raises(KeyStoreError, match=r"no private key of 'ev_host_x'.*scripts/keys init"):
        Signer.from_keystore(keystore, "ev_host_x")
    with pytest.raises(KeyStoreError, match=r"given no keystore.*run.security: off"):
        load_party("", "dso_node")
    with pytest.raises(KeyStoreError, match=r"no keystore at .*no public/"):
        Verifier.from_keystore(keystore / "nowhere")
    key = keystore / "private" / "ev_host_home.pem"
    os.chmod(key, 0o644)
    with pytest.raises(KeyStoreError, match=r"readable by others.*chmod 600"):
        Signer.from_keystore(keystore, "ev_host_home")
    os.chmod(key, 0o600)
    # A private key that is not the pair of the keystore's public key (a wrong copy).
    (keystore / "private" / "ev_host_office.pem").write_bytes(key.read_bytes())
    with pytest.raises(KeyStoreError, match="not the pair of"):
        Signer.from_keystore(keystore, "ev_host_office")
