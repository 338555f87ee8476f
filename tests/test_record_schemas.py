"""Every message a run logs validates against the JSON Schema its channel carries, for a strict reader
(jsonschema, draft 2020-12): a value that is unknown is left out (not required), never null.
The one exception is documented in runlog/schemas.py: array items of a drive that did not answer
(``tpdo_rx_ns``) are null, so a run without lost frames is the claim here."""

from __future__ import annotations

import collections
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent


def invalid_messages(path: Path) -> tuple[dict[str, int], dict[str, str], int]:
    bad: collections.Counter = collections.Counter()
    first: dict[str, str] = {}
    n = 0
    validators = {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if schema is None or schema.encoding != "jsonschema":
                continue
            v = validators.get(schema.id)
            if v is None:
                v = validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            n += 1
            err = next(iter(v.iter_errors(json.loads(msg.data))), None)
            if err is not None:
                bad[channel.topic] += 1
                first.setdefault(channel.topic, f"{err.message} at {'/'.join(map(str, err.path))}")
    return dict(bad), first, n


@pytest.mark.parametrize("extra", [[], ["--dut", "{python} examples/dut_canopen.py"]], ids=["firmware", "dut"])
def test_every_record_of_a_run_validates_against_its_schema(tmp_path, extra):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "tools.cli", "bench", "--mode", "lockstep", "--transport",
                        "udp_multicast", "--quiet", "--duration", "1", "--rate", "250", "--out", str(out), *extra],
                       cwd=ROOT, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    bad, first, n = invalid_messages(out / "run.mcap")
    assert n > 1000
    assert bad == {}, first


def test_a_schema_requires_every_property_but_the_optional_ones():
    from runlog import schemas

    truth = schemas.PLANT_TRUTH
    assert "actuation_latency_us" not in truth["required"] and "sync_counter" not in truth["required"]
    assert {"t", "x", "drive_states", "target_permille"} <= set(truth["required"])
    assert "sample_age_us" not in schemas.FIRMWARE_CYCLE["required"]
    assert "can_id" not in schemas.INJECTION["required"]
    jsonschema.validate({"kind": "drive_fault", "detail": "drive 1", "t": 1.0}, schemas.INJECTION)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"kind": "drop_tx", "can_id": None, "detail": "", "t": 1.0}, schemas.INJECTION)
