"""The runnable examples of the docs run as they stand (each block after a
``<!-- runnable -->`` line)."""

import re
import warnings
from pathlib import Path

DOCS = Path(__file__).parent.parent / "docs"
RUNNABLE = re.compile(r"<!-- runnable -->\n```python\n(.*?)```", re.DOTALL)


def runnable_blocks(name: str) -> list[str]:
    return RUNNABLE.findall((DOCS / name).read_text())


def test_planning_examples_run() -> None:
    blocks = runnable_blocks("planning.md")
    assert blocks, "docs/planning.md lost its runnable examples"
    for block in blocks:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            namespace: dict = {}
            exec(compile(block, "docs/planning.md", "exec"), namespace)  # noqa: S102
        # the dense-reward SAC falls back to the paper's planner, and says so once
        fallbacks = [
            w for w in caught if "instead" in str(w.message) and "planner='paper'" in str(w.message)
        ]
        assert len(fallbacks) == 1, [str(w.message) for w in caught]
        assert type(namespace["sac_planner"].planner).__name__ == "PaperCEM"
        assert namespace["planner"].last_episode_plans[0], "no plans after one episode"
