"""Fuzz campaign: thousands of cases of the loader and command-line fuzz of
``tests/test_fuzz.py`` (its generators and checks, seeded), with counts.

    python experiments/fuzz_campaign.py [--scenarios 2000] [--cli 600] [--seed 0] [--out FILE.json]

Each scenario case is a TOML file that either loads or is rejected with a one-line
ScenarioError naming the file, key and value; each CLI case (solve, sweep, rollout in
turn) ends with a nonzero exit and a one-line error. Anything else (another exception, a
traceback, a multi-line or nameless error, a zero exit) is counted as "other" with its
first example; the campaign's claim is that "other" is 0.
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import test_fuzz as fz  # noqa: E402


def _other(examples: list, label: str, exc: BaseException):
    if len(examples) < 10:
        examples.append({"case": label, "error": "".join(traceback.format_exception_only(exc)).strip()[:2000]})


def scenario_campaign(n: int, seed: int, folder: Path) -> dict:
    counts = collections.Counter()
    by_kind = collections.defaultdict(collections.Counter)
    examples: list = []
    for i in range(n):
        rnd = random.Random(f"{seed}-scenario-{i}")
        kind, text = fz.mutate_scenario(rnd)
        path = folder / f"case_{i}.toml"
        path.write_text(text, errors="surrogatepass")
        try:
            got = fz.check_load(path)
        except Exception as exc:  # noqa: BLE001  (any other outcome is what this counts)
            got = "other"
            _other(examples, f"scenario {i} ({kind}): {path}", exc)
            path.rename(folder / f"other_{i}.toml")
        else:
            path.unlink()
        counts[got] += 1
        by_kind[kind][got] += 1
        if (i + 1) % 200 == 0:
            print(f"  scenarios {i + 1}/{n}: {dict(counts)}", flush=True)
    return {"tried": n, **{k: counts[k] for k in ("loaded", "rejected", "other")},
            "by_kind": {k: dict(v) for k, v in sorted(by_kind.items())}, "other_examples": examples}


def cli_campaign(n: int, seed: int, folder: Path) -> dict:
    files = fz.Files(folder)
    makers = {"solve": fz.solve_args, "sweep": fz.sweep_args, "rollout": fz.rollout_args}
    counts = collections.Counter()
    by_cmd = collections.defaultdict(collections.Counter)
    examples: list = []
    for i in range(n):
        cmd = list(makers)[i % 3]
        rnd = random.Random(f"{seed}-cli-{i}")
        argv = makers[cmd](rnd, files)
        try:
            got = fz.check_cli(cmd, argv)
        except Exception as exc:  # noqa: BLE001
            got = "other"
            _other(examples, f"{cmd} {argv}", exc)
        counts[got] += 1
        by_cmd[cmd][got] += 1
        if (i + 1) % 150 == 0:
            print(f"  cli {i + 1}/{n}: {dict(counts)}", flush=True)
    return {"tried": n, **{k: counts[k] for k in ("rejected", "other")},
            "by_command": {k: dict(v) for k, v in by_cmd.items()}, "other_examples": examples}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=2000)
    ap.add_argument("--cli", type=int, default=600)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    res = {"seed": a.seed}
    with tempfile.TemporaryDirectory(prefix="fuzz-campaign-") as tmp:
        tmp = Path(tmp)
        examples = []
        if a.scenarios > 0:
            t0 = time.perf_counter()
            sl = res["scenario_loader"] = scenario_campaign(a.scenarios, a.seed, tmp)
            sl["wall_s"] = time.perf_counter() - t0
            print(f"scenario loader: tried {sl['tried']}, loaded {sl['loaded']}, rejected with a clear "
                  f"error {sl['rejected']}, other {sl['other']} ({sl['wall_s']:.0f} s)", flush=True)
            examples += sl["other_examples"]
        if a.cli > 0:
            t0 = time.perf_counter()
            (tmp / "cli").mkdir()
            c = res["cli"] = cli_campaign(a.cli, a.seed, tmp / "cli")
            c["wall_s"] = time.perf_counter() - t0
            print(f"command lines: tried {c['tried']}, rejected with a clear error {c['rejected']}, "
                  f"other {c['other']} ({c['wall_s']:.0f} s); by command {c['by_command']}", flush=True)
            examples += c["other_examples"]
        for ex in examples:
            print("OTHER:", ex["case"], "->", ex["error"].splitlines()[-1][:300])
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=1))
    return 0 if not examples else 1


if __name__ == "__main__":
    sys.exit(main())
