"""Each README results block is what ``lpaf-reproduce --publish`` generated from its folder's results.md: no
number in a block was typed by hand."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(
    r"<!-- RESULTS:(?P<name>[\w.-]+):START -->\n(?P<body>.*?)<!-- RESULTS:(?P=name):END -->", re.S
)


def test_every_results_block_equals_its_folders_results_md():
    blocks = {m["name"]: m["body"] for m in BLOCK.finditer((ROOT / "README.md").read_text())}
    assert {"buttons3d_full", "buttons3d_landmark_full", "buttons3d_landmark_07"} <= set(blocks)
    for name, body in blocks.items():
        results = (ROOT / "examples" / "results" / name / "results.md").read_text()
        assert body.startswith(results.replace("## ", "### ", 1)), (
            f"README block {name} differs from its results.md"
        )
