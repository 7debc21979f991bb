"""compare.py A B: bit-compare telemetry.npz and numeric summary fields of two bitcheck dirs."""

import json
import pathlib
import sys

import numpy as np

a, b = map(pathlib.Path, sys.argv[1:3])
bad = 0
for da in sorted(p for p in a.iterdir() if p.is_dir() and not p.name.startswith("cache")):
    db = b / da.name
    if not db.exists():
        print(f"{da.name}: missing in {b}")
        bad += 1
        continue
    ta, tb = np.load(da / "telemetry.npz"), np.load(db / "telemetry.npz")
    diffs = []
    for k in sorted(set(ta.files) | set(tb.files)):
        if k not in ta.files or k not in tb.files:
            diffs.append(f"{k}: only in one")
            continue
        x, y = ta[k], tb[k]
        if x.shape != y.shape or x.dtype != y.dtype:
            diffs.append(f"{k}: shape/dtype {x.shape}{x.dtype} vs {y.shape}{y.dtype}")
        elif not np.array_equal(x, y, equal_nan=True):
            d = np.nanmax(np.abs(x.astype(float) - y.astype(float)))
            diffs.append(f"{k}: max|diff| {d:.3g}")
    sa, sb = (
        json.loads((da / "summary.json").read_text()),
        json.loads((db / "summary.json").read_text()),
    )

    def flat(d, p=""):
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, p + k + "."))
            else:
                out[p + k] = v
        return out

    fa, fb = flat(sa), flat(sb)
    skip = (
        "time",
        "seconds",
        "version",
        "wall",
        "_s",
        "host",
        "date",
        "started",
        "finished",
        "python",
        "numpy",
        "git",
    )
    for k in sorted(set(fa) | set(fb)):
        if any(s in k.lower() for s in skip):
            continue
        if fa.get(k) != fb.get(k):
            diffs.append(f"summary {k}: {fa.get(k)!r} vs {fb.get(k)!r}")
    print(f"{da.name}: {'IDENTICAL' if not diffs else 'DIFF'} ({len(ta.files)} arrays)")
    for d in diffs:
        print("   ", d)
    bad += bool(diffs)
sys.exit(1 if bad else 0)
