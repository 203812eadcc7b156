"""The README's Python examples run (each ```python block, in order, in one namespace)."""

import re
from pathlib import Path

import jax

README = Path(__file__).resolve().parents[1] / "README.md"
# Blocks that need several hosts or a device mesh the test machine does not have.
NOT_RUNNABLE = ("jax.distributed.initialize", "NamedSharding(mesh")


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(README.parent)
    namespace = {}
    ran = 0
    with jax.numpy_rank_promotion("allow"):  # user code, not library code
        for block in blocks:
            if any(s in block for s in NOT_RUNNABLE):
                continue
            exec(compile(block, str(README), "exec"), namespace)
            ran += 1
    assert ran >= 4
