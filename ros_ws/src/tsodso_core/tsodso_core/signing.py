"""Ed25519 signatures on the graph's messages, so no participant can speak in another's name.

Pure (no rclpy). The primitives are the ``cryptography`` package's Ed25519 (RFC 8032); this
module only frames what is signed and where the keys live. DDS itself stays open (the PyPI
wheels' Fast DDS has no security plugins; see docs/security.md for SROS2 on a system ROS 2).

**Keystore** (``scripts/keys init KEYSTORE``): ``KEYSTORE/public/<party>.pub`` holds the PEM
public key of every party (each machine gets them all); ``KEYSTORE/private/<party>.pem`` the
PKCS#8 private key of one, mode 0600 (each machine gets only its own). A party is a node name:
an EV host (``ev_host_home``), ``dso_node``, ``tso_node``, ``lapg_trainer``, or ``operator``
(who may swap a host's live policy).

**What is signed** (:func:`signed_bytes`): a domain tag, the message kind, the run id (a nonce
the DSO, TSO or trainer announce for the run), the sequence (tick or iteration), the sender and
the SHA-256 digest of the payload (:func:`payload_digest`), each length-prefixed. The message
carries the digest (hex) and the signature (hex) beside its payload; a receiver recomputes the
digest from the payload it got and checks both (:meth:`Verifier.check`).
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

DOMAIN = b"tsodso-sig-v1"
SECURITY_MODES = ("signed", "off")
OPERATOR = "operator"

# Why a signed message is rejected (the receivers count rejections by these causes).
UNSIGNED = "unsigned"
DIGEST_MISMATCH = "payload does not match its digest"
UNKNOWN_SENDER = "sender has no public key in the keystore"
WRONG_KEY = "signed with another key than the sender's"
OTHER_RUN = "for another run (replay)"
NOT_OPEN = "for a tick or iteration that is not open"


class KeyStoreError(ValueError):
    """A key is missing, unreadable, too open or not the pair of its public key; says the fix."""


def new_run_id() -> str:
    """A fresh nonce naming one run (128 random bits, hex)."""
    return secrets.token_hex(16)


# --- what is signed --------------------------------------------------------------------------
def _chunk(data: bytes) -> bytes:
    return struct.pack("<Q", len(data)) + data


def payload_digest(parts: Iterable[tuple[str, Any]]) -> str:
    """SHA-256 (hex) of a payload given as (type code, value) parts, in a fixed order.

    Codes: ``f`` float64 array, ``i`` int64 array, ``b`` bool array, ``S`` list of str,
    ``s`` str, ``n`` int, ``x`` float. Values are normalised by code, not by Python type, so a
    sender's numpy arrays and a receiver's message sequences give the same digest.
    """
    h = hashlib.sha256()
    for code, value in parts:
        h.update(code.encode())
        if code == "f":
            h.update(_chunk(np.ascontiguousarray(value, dtype="<f8").tobytes()))
        elif code == "i":
            h.update(_chunk(np.ascontiguousarray(value, dtype="<i8").tobytes()))
        elif code == "b":
            h.update(_chunk(np.ascontiguousarray(value, dtype=bool).astype(np.uint8).tobytes()))
        elif code == "S":
            h.update(struct.pack("<Q", len(value)))
            for s in value:
                h.update(_chunk(str(s).encode()))
        elif code == "s":
            h.update(_chunk(str(value).encode()))
        elif code == "n":
            h.update(struct.pack("<q", int(value)))
        elif code == "x":
            h.update(struct.pack("<d", float(value)))
        else:
            raise ValueError(f"payload_digest: unknown type code {code!r}")
    return h.hexdigest()


def signed_bytes(kind: str, run_id: str, seq: int, sender: str, digest_hex: str) -> bytes:
    """The bytes a signature covers: domain, kind, run id, sequence, sender, payload digest."""
    fields = (kind.encode(), run_id.encode(), struct.pack("<q", int(seq)), sender.encode())
    return DOMAIN + b"".join(_chunk(f) for f in fields) + _chunk(bytes.fromhex(digest_hex))


@dataclass(frozen=True)
class Envelope:
    """What a signed message carries beside its payload."""

    kind: str
    run_id: str
    seq: int
    sender: str
    payload_sha256: str
    signature: str


# --- keys ------------------------------------------------------------------------------------
def private_path(keystore: Path, party: str) -> Path:
    return Path(keystore) / "private" / f"{party}.pem"


def public_path(keystore: Path, party: str) -> Path:
    return Path(keystore) / "public" / f"{party}.pub"


def _public_pem(key: Ed25519PublicKey) -> bytes:
    return key.public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    )


def init_keystore(keystore: Path, parties: Sequence[str], replace: bool = False) -> list[str]:
    """Make a key pair for each party without one (all of them with ``replace``: rotation).

    A party whose public key is here has one (its private key may live on its own machine),
    so it is kept. Returns the parties given a new key. Private keys are written 0600 in a
    0700 folder.
    """
    keystore = Path(keystore)
    (keystore / "public").mkdir(parents=True, exist_ok=True)
    (keystore / "private").mkdir(parents=True, exist_ok=True)
    os.chmod(keystore / "private", 0o700)
    made = []
    for party in dict.fromkeys(parties):
        if not party or "/" in party or party.startswith("."):
            raise KeyStoreError(f"party name {party!r}: give a node name such as ev_host_home")
        priv, pub = private_path(keystore, party), public_path(keystore, party)
        if not replace and pub.exists():
            continue  # the party has a key: here, or its private half on its own machine
        if not replace and priv.exists():  # only the public half is lost: derive it again
            key = serialization.load_pem_private_key(priv.read_bytes(), password=None)
            pub.write_bytes(_public_pem(key.public_key()))
            continue
        key = Ed25519PrivateKey.generate()
        pem = key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
        tmp = priv.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(pem)
        os.replace(tmp, priv)
        pub.write_bytes(_public_pem(key.public_key()))
        made.append(party)
    return made


def public_keys(keystore: Path) -> dict[str, Ed25519PublicKey]:
    """Every party's public key in ``keystore/public``."""
    folder = Path(keystore) / "public"
    if not folder.is_dir():
        raise KeyStoreError(
            f"no keystore at {keystore} (no public/ folder): make one with "
            f"`scripts/keys init {keystore}`, or set run.keystore to the one you made"
        )
    out = {}
    for path in sorted(folder.glob("*.pub")):
        try:
            key = serialization.load_pem_public_key(path.read_bytes())
        except ValueError as exc:
            raise KeyStoreError(f"{path} is not a PEM public key ({exc}): make it again") from None
        if not isinstance(key, Ed25519PublicKey):
            raise KeyStoreError(f"{path} is not an Ed25519 key: make it with scripts/keys init")
        out[path.stem] = key
    return out


class Signer:
    """One party's private key: signs what that party sends."""

    def __init__(self, party: str, key: Ed25519PrivateKey) -> None:
        self.party, self._key = party, key

    @classmethod
    def from_keystore(cls, keystore: Path, party: str) -> Signer:
        """Load ``party``'s private key, refusing one that is missing, readable by others or
        not the pair of the keystore's public key of that party."""
        priv, pub = private_path(keystore, party), public_path(keystore, party)
        if not priv.is_file():
            raise KeyStoreError(
                f"no private key of '{party}' at {priv}: make one with `scripts/keys init "
                f"{keystore} {party}` (or copy this machine's key there, mode 0600)"
            )
        if stat.S_IMODE(priv.stat().st_mode) & 0o077:
            raise KeyStoreError(
                f"the private key {priv} is readable by others "
                f"(mode {stat.S_IMODE(priv.stat().st_mode):o}): chmod 600 {priv}"
            )
        try:
            key = serialization.load_pem_private_key(priv.read_bytes(), password=None)
        except ValueError as exc:
            raise KeyStoreError(f"{priv} is not a PEM private key ({exc}): make it again") from None
        if not isinstance(key, Ed25519PrivateKey):
            raise KeyStoreError(f"{priv} is not an Ed25519 key: make it with scripts/keys init")
        if not pub.is_file() or pub.read_bytes() != _public_pem(key.public_key()):
            raise KeyStoreError(
                f"the private key of '{party}' ({priv}) is not the pair of {pub}"
                f"{' (missing)' if not pub.is_file() else ''}: copy the matching pair from the "
                "machine that made it, or rotate with `scripts/keys init --replace` and give "
                "every machine the new public/ folder"
            )
        return cls(party, key)

    def sign(self, kind: str, run_id: str, seq: int, digest_hex: str) -> str:
        """Hex signature of (kind, run id, seq, this party, payload digest)."""
        return self._key.sign(signed_bytes(kind, run_id, seq, self.party, digest_hex)).hex()

    def envelope(self, kind: str, run_id: str, seq: int, digest_hex: str) -> Envelope:
        return Envelope(
            kind, run_id, seq, self.party, digest_hex, self.sign(kind, run_id, seq, digest_hex)
        )


def load_party(keystore: str | Path, party: str) -> tuple[Signer, Verifier]:
    """A node's signer and everybody's public keys (run.security: signed), or one clear error."""
    if not str(keystore):
        raise KeyStoreError(
            f"run.security is signed but '{party}' was given no keystore: start it with "
            "scripts/launch.py (which provisions one), give its keystore parameter a folder "
            "made by `scripts/keys init KEYSTORE`, or set run.security: off"
        )
    return Signer.from_keystore(Path(keystore), party), Verifier.from_keystore(Path(keystore))


class Verifier:
    """Every party's public key: checks who sent a message, for which run and payload."""

    def __init__(self, keys: dict[str, Ed25519PublicKey]) -> None:
        self.keys = dict(keys)

    @classmethod
    def from_keystore(cls, keystore: Path) -> Verifier:
        return cls(public_keys(keystore))

    def check(self, env: Envelope, digest_hex: str, run_id: str | Sequence[str]) -> str:
        """'' if ``env`` is a valid signature of ``env.sender`` over the payload whose digest
        the receiver computed (``digest_hex``) for the run ``run_id`` (or one of several);
        else the cause of its rejection. The sequence is the caller's to check."""
        if not env.signature:
            return UNSIGNED
        if env.payload_sha256 != digest_hex:
            return DIGEST_MISMATCH
        key = self.keys.get(env.sender)
        if key is None:
            return UNKNOWN_SENDER
        try:
            sig = bytes.fromhex(env.signature)
            key.verify(sig, signed_bytes(env.kind, env.run_id, env.seq, env.sender, digest_hex))
        except (InvalidSignature, ValueError):
            return WRONG_KEY
        runs = (run_id,) if isinstance(run_id, str) else tuple(run_id)
        if env.run_id not in runs:
            return OTHER_RUN
        return ""
