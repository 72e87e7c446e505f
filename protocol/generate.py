#!/usr/bin/env python3
"""Generates the PDMS codecs, docs tables and test vectors from protocol/pdms.toml.

    generate.py            write every generated file
    generate.py --check    write nothing; exit 1 naming the files that differ from what would be written

Outputs: firmware/lib/pnav_protocol/pdms_protocol.h, host/pnav/protocol/generated.py, the GENERATED regions of
docs/protocol.md, protocol/vectors/{valid,invalid}.json and protocol/tests/vectors.inc.
Uses only the standard library (tomllib, or tomli on Python 3.10).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent))

from pdms_model import Model, load_model

ROOT = Path(__file__).resolve().parent.parent
DEFINITION = ROOT / "protocol" / "pdms.toml"


def _tool(name: str) -> str:
    beside = Path(sys.executable).parent / name
    found = str(beside) if beside.exists() else shutil.which(name)
    if found is None:
        raise OSError(f"{name} is needed to format the generated code; run `make setup`")
    return found


def formatted(path: Path, text: str) -> str:
    """The generated code as the project's formatters write it, so `make lint` accepts it unchanged."""
    if path.suffix in (".h", ".inc"):
        command = [_tool("clang-format"), f"--assume-filename={path.with_suffix('.h')}"]
    elif path.suffix == ".py":
        command = [_tool("ruff"), "format", "--quiet", f"--stdin-filename={path}", "-"]
    else:
        return text
    result = subprocess.run(command, input=text, capture_output=True, text=True, cwd=ROOT, check=False)
    if result.returncode != 0:
        raise OSError(f"formatting {path.relative_to(ROOT)} failed: {result.stderr.strip()}")
    return result.stdout


def outputs(model: Model) -> dict[Path, str]:
    import gen_cpp
    import gen_docs
    import gen_python
    import gen_vectors

    files: dict[Path, str] = {
        ROOT / "firmware" / "lib" / "pnav_protocol" / "pdms_protocol.h": gen_cpp.render(model),
        ROOT / "host" / "pnav" / "protocol" / "generated.py": gen_python.render(model),
    }
    docs_path = ROOT / "docs" / "protocol.md"
    current_docs = docs_path.read_text() if docs_path.exists() else gen_docs.SKELETON
    files[docs_path] = gen_docs.render(model, current_docs)
    valid, invalid, inc = gen_vectors.render(model)
    files[ROOT / "protocol" / "vectors" / "valid.json"] = valid
    files[ROOT / "protocol" / "vectors" / "invalid.json"] = invalid
    files[ROOT / "protocol" / "tests" / "vectors.inc"] = inc
    return {path: formatted(path, text) for path, text in files.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if a generated file is stale")
    parser.add_argument("--definition", type=Path, default=DEFINITION)
    args = parser.parse_args(argv)
    try:
        model = load_model(args.definition)
    except (ValueError, OSError) as error:
        print(f"generate: error: {error}", file=sys.stderr)
        return 2
    stale: list[str] = []
    try:
        files = outputs(model)
    except OSError as error:
        print(f"generate: error: {error}", file=sys.stderr)
        return 2
    for path, text in files.items():
        current = path.read_text() if path.exists() else None
        if current == text:
            continue
        stale.append(str(path.relative_to(ROOT)))
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
    if args.check:
        if stale:
            print(
                "generate: stale generated files (run `make generate`): " + ", ".join(stale),
                file=sys.stderr,
            )
            return 1
        print("generate: generated files are up to date")
        return 0
    print("generate: wrote " + (", ".join(stale) if stale else "nothing (all up to date)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
