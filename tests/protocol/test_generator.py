"""The generator: generated files are fresh, a changed definition is detected, bad definitions are refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from pdms_testlib import MODEL, PROTOCOL_DIR, REPO_ROOT

import pnav.protocol as proto

GENERATE = PROTOCOL_DIR / "generate.py"


def run_generate(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(GENERATE), *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120
    )


def test_generated_files_are_up_to_date() -> None:
    # GIVEN the checked-in generated files WHEN the generator checks them THEN none is stale
    result = run_generate("--check")
    assert result.returncode == 0, result.stderr


def test_a_changed_definition_makes_the_check_fail_and_names_the_files(tmp_path: Path) -> None:
    # GIVEN a definition with one field renamed
    changed = tmp_path / "pdms.toml"
    text = (PROTOCOL_DIR / "pdms.toml").read_text()
    changed.write_text(text.replace('name = "host_uptime_ms"', 'name = "host_time_ms"', 1))
    # WHEN checked against the files generated from the real one THEN it fails naming the stale outputs
    result = run_generate("--check", "--definition", str(changed))
    assert result.returncode == 1
    for name in ("pdms_protocol.h", "generated.py", "protocol.md", "valid.json"):
        assert name in result.stderr


def test_hash_and_crc_extra_follow_the_definition() -> None:
    # GIVEN the loaded definition THEN the generated Python carries its hash and per-message CRC_EXTRA
    assert MODEL.definition_hash == proto.DEFINITION_HASH
    assert {m.name: m.crc_extra for m in MODEL.messages} == {k.name: v for k, v in proto.CRC_EXTRA.items()}
    header = (REPO_ROOT / "firmware" / "lib" / "pnav_protocol" / "pdms_protocol.h").read_text()
    assert f"kDefinitionHash = 0x{MODEL.definition_hash:08X}UL" in header


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (("id = 0x02", "id = 0x01"), ["duplicate message id"]),
        (
            (
                'type = "u32" },\n]\n\n[[messages]]\nname = "SET_RELAYS"',
                'type = "u33" },\n]\n\n[[messages]]\nname = "SET_RELAYS"',
            ),
            ["HEARTBEAT.host_uptime_ms", "unknown type 'u33'"],
        ),
        (("max_host_frame_bytes = 64", "max_host_frame_bytes = 12"), ["largest host->board frame", "12"]),
        (("min = 1, max = 64", "min = 65, max = 64"), ["CONFIGURE_STREAM.averaging_samples", "min > max"]),
        (("[protocol]", "[protocol]\nbogus = 1"), ["unknown key(s) bogus"]),
    ],
)
def test_bad_definitions_are_refused_with_a_clear_error(
    tmp_path: Path, edit: tuple[str, str], words: list[str]
) -> None:
    # GIVEN a definition with one mistake WHEN generated THEN exit 2 and a message naming the problem
    text = (PROTOCOL_DIR / "pdms.toml").read_text()
    assert edit[0] in text
    bad = tmp_path / "pdms.toml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    result = run_generate("--check", "--definition", str(bad))
    assert result.returncode == 2
    for word in words:
        assert word in result.stderr


def test_check_never_writes_even_when_stale(tmp_path: Path) -> None:
    # GIVEN a definition that would change every output WHEN run with --check THEN no file is touched
    outputs = [
        REPO_ROOT / "firmware" / "lib" / "pnav_protocol" / "pdms_protocol.h",
        REPO_ROOT / "host" / "pnav" / "protocol" / "generated.py",
        REPO_ROOT / "docs" / "protocol.md",
        PROTOCOL_DIR / "vectors" / "valid.json",
        PROTOCOL_DIR / "vectors" / "invalid.json",
        PROTOCOL_DIR / "tests" / "vectors.inc",
    ]
    before = {path: (path.stat().st_mtime_ns, path.read_bytes()) for path in outputs}
    changed = tmp_path / "pdms.toml"
    changed.write_text((PROTOCOL_DIR / "pdms.toml").read_text().replace("version = 1", "version = 2", 1))
    assert run_generate("--check", "--definition", str(changed)).returncode == 1
    assert {path: (path.stat().st_mtime_ns, path.read_bytes()) for path in outputs} == before
