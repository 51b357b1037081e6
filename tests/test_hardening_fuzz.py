"""A bounded schemathesis run over the explorer's OpenAPI schema: every check, no failure.

``schemathesis run`` (every check: server errors, status codes, content types, headers and
bodies against the schema, schema-valid data accepted, invalid data rejected, unsupported
methods) against a real ``vcnode-app serve`` on 127.0.0.1, with the settings of
``tests/fuzz/schemathesis.toml``: up to 300 examples per operation (60 for ``/api/mpc``,
whose valid requests run until the short timeout this server gets), seed 0, 2 workers;
about a minute on the 2-core machine. Run it alone with ``pytest -m fuzz``. The figures
(requests, statuses) are printed (``pytest -s``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

CONFIG = Path(__file__).resolve().parent / "fuzz" / "schemathesis.toml"

pytestmark = pytest.mark.server


def _schemathesis() -> str:
    found = shutil.which("schemathesis") or str(Path(sys.executable).with_name("schemathesis"))
    assert Path(found).exists(), "pip install -e '.[test]' installs schemathesis"
    return found


@pytest.mark.fuzz
def test_schemathesis_finds_nothing(start_explorer, tmp_path: Path) -> None:
    server = start_explorer(recordings="off", env={"VCNODE_MPC_TIMEOUT_S": "1", "VCNODE_IDENTIFY_TIMEOUT_S": "10"})
    reports = tmp_path / "reports"
    done = subprocess.run([_schemathesis(), "--config-file", str(CONFIG), "run", f"{server.url}/openapi.json",
                           "--checks", "all", "--workers", "2", "--seed", "0", "--report", "ndjson",
                           "--report-dir", str(reports)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    statuses: Counter[tuple[str, int]] = Counter()
    for line in next(reports.glob("*.ndjson")).read_text().splitlines():
        finished = json.loads(line).get("ScenarioFinished")
        for interaction in ((finished or {}).get("recorder") or {}).get("interactions", {}).values():
            response = interaction.get("response") or {}
            statuses[(interaction["request"]["method"], int(response.get("status_code", 0)))] += 1
    total = sum(statuses.values())
    print(f"\nschemathesis: {total} requests; statuses {dict(sorted(statuses.items()))}")
    assert done.returncode == 0, done.stdout[-6000:] + done.stderr[-2000:]
    assert total >= 500
    server_errors = {k: n for k, n in statuses.items() if k[1] >= 500 and k[1] not in (503, 504)}
    assert not server_errors, server_errors
    assert not any("Traceback" in line for line in server.err), "".join(server.err)[-3000:]
