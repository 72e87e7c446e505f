"""Runs every benchmark module tests/bench/bench_*.py, prints one table and writes JSON per module.

A benchmark module defines ``run() -> list[dict]``; each dict is one figure with the keys
``name`` (str), ``value`` (float), ``unit`` (str) and optionally ``target`` (str, e.g. ">= 50000")
and ``note`` (str). Figures are printed, never asserted: speed is not judged by timed tests.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent


def load_module(path: Path) -> Any:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def format_value(value: float) -> str:
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    return f"{value:.3g}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("build/bench"))
    parser.add_argument("--only", default="", help="run only modules whose name contains this text")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(BENCH_DIR))
    rows: list[tuple[str, dict[str, Any]]] = []
    failed = 0
    for path in sorted(BENCH_DIR.glob("bench_*.py")):
        if args.only and args.only not in path.stem:
            continue
        started = time.monotonic()
        try:
            results = load_module(path).run()
        except Exception as error:  # a broken benchmark is reported, the others still run
            print(f"bench: {path.stem} failed: {error!r}", file=sys.stderr)
            failed += 1
            continue
        elapsed_s = time.monotonic() - started
        (args.out / f"{path.stem}.json").write_text(
            json.dumps({"module": path.stem, "elapsed_s": elapsed_s, "results": results}, indent=2) + "\n"
        )
        rows.extend((path.stem.removeprefix("bench_"), result) for result in results)
    width = max([len(r["name"]) for _, r in rows] + [10])
    print(f"{'module':<12} {'figure':<{width}} {'value':>14} {'unit':<12} {'target':<14} note")
    for module, result in rows:
        print(
            f"{module:<12} {result['name']:<{width}} {format_value(float(result['value'])):>14} "
            f"{result['unit']:<12} {result.get('target', ''):<14} {result.get('note', '')}"
        )
    print(f"bench: JSON written under {args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
