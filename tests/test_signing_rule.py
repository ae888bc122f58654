"""One rule for the MAVLink 2 signing passphrase on both sides (companion and vehicle).

64 hexadecimal digits are the key itself; anything else is hashed with SHA-256 exactly as given
(MAVProxy's ``signing setup`` convention, no stripping); an empty key is an error on both sides.
"""

from __future__ import annotations

import argparse
import hashlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from quadlink.link import signing_key_bytes
from sim_vehicle.cli import parse_signing_key


@given(st.text(min_size=1, max_size=80))
def test_both_sides_derive_the_same_key(text):
    assert signing_key_bytes(text) == parse_signing_key(text)
    assert len(signing_key_bytes(text)) == 32


@given(st.binary(min_size=32, max_size=32))
def test_64_hex_digits_are_the_key(key):
    for text in (key.hex(), key.hex().upper()):
        assert signing_key_bytes(text) == parse_signing_key(text) == key


def test_whitespace_is_part_of_the_passphrase():
    assert signing_key_bytes("secret ") == hashlib.sha256(b"secret ").digest() != signing_key_bytes("secret")
    assert parse_signing_key("secret ") == signing_key_bytes("secret ")


def test_empty_key_is_refused_on_both_sides():
    with pytest.raises(ValueError):
        signing_key_bytes("")
    with pytest.raises(argparse.ArgumentTypeError):
        parse_signing_key("")
