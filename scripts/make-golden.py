#!/usr/bin/env python3
"""Golden vectors for the codec, made by an independent tool: cantools (PyPI, `pip install cantools`).

For each message of dbc/launcher.dbc, cantools encodes a few sets of physical values; the fixture
keeps the frame bytes and cantools' own decoding of them. tests/codec_golden.rs checks that
launchbench decodes the bytes to the same values and encodes the values to the same bytes.
Run: python3 scripts/make-golden.py > tests/fixtures/launcher_golden.json
"""
import json
import random
import sys

import cantools

db = cantools.database.load_file("dbc/launcher.dbc")
rng = random.Random(20261213)
vectors = []
for msg in db.messages:
    for _ in range(6):
        values = {}
        for s in msg.signals:
            lo = s.minimum if s.minimum is not None else 0
            hi = s.maximum if s.maximum is not None else 1
            if s.is_float:
                v = rng.uniform(lo, hi)
            else:
                raw = rng.randint(int(round((lo - s.offset) / s.scale)), int(round((hi - s.offset) / s.scale)))
                v = raw * s.scale + s.offset
            values[s.name] = v
        data = msg.encode(values, scaling=True, strict=False)
        decoded = msg.decode(data, decode_choices=False, scaling=True)
        vectors.append({
            "id": msg.frame_id,
            "name": msg.name,
            "data": data.hex().upper(),
            "signals": {k: float(v) for k, v in decoded.items()},
        })
json.dump({"tool": f"cantools {cantools.__version__}", "dbc": "dbc/launcher.dbc", "vectors": vectors}, sys.stdout, indent=1)
print()
