"""The README's promises about the repository itself."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)


def test_ci_runs_the_readme_test_command():
    readme = _commands((ROOT / "README.md").read_text())
    test_cmd = [c for c in readme if "pytest" in c]
    assert len(test_cmd) == 1, "the README should give exactly one test command"
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd[0].strip() in ci.splitlines(), ".ci/run must run the README's test command"
    assert "set -euo pipefail" in ci


def _config_classes() -> list[type]:
    from rgm_jax.data import DatasetConfig, SplitSpec
    from rgm_jax.data.ground_truth import GroundTruthConfig
    from rgm_jax.data.maps import MapSplit
    from rgm_jax.data.problems import ProblemConfig
    from rgm_jax.demo import DemoConfig
    from rgm_jax.evaluate import EvalConfig
    from rgm_jax.planner.config import PlannerConfig
    from rgm_jax.train import Hyper, ModelConfig
    from rgm_jax.train.loop import RunConfig

    return [PlannerConfig, GroundTruthConfig, ProblemConfig, MapSplit, DatasetConfig, SplitSpec,
            ModelConfig, Hyper, RunConfig, EvalConfig, DemoConfig]


def _config_sections() -> dict[str, list[str]]:
    """Table rows of docs/config.md under each ``## ...`` heading, keyed by the heading."""
    sections: dict[str, list[str]] = {}
    rows: list[str] = []
    for line in (ROOT / "docs" / "config.md").read_text().splitlines():
        if line.startswith("## "):
            rows = sections.setdefault(line, [])
        elif line.startswith("|"):
            rows.append(line)
    return sections


def _field_rows(cls: type, sections: dict[str, list[str]]) -> dict[str, list[str]]:
    """field name -> the rows ``| `name` | ...`` of the section whose heading names ``cls``."""
    import dataclasses

    heads = [h for h in sections if f"`{cls.__name__}`" in h]
    assert len(heads) == 1, f"docs/config.md needs one '## ' heading naming `{cls.__name__}`"
    rows = sections[heads[0]]
    return {f.name: [r for r in rows if r.startswith(f"| `{f.name}` |")]
            for f in dataclasses.fields(cls)}


def test_every_config_field_is_documented():
    sections = _config_sections()
    for cls in _config_classes():
        missing = [name for name, rows in _field_rows(cls, sections).items() if not rows]
        assert not missing, (f"docs/config.md: {cls.__name__} fields {missing} have no table row "
                             "('| `name` | default | meaning |') in its section")


def test_config_field_defaults_are_documented():
    """The default column holds the code's default as ``repr`` in backticks (a nested config
    left at its own defaults as `Class()`, a field without a default as "required")."""
    import dataclasses

    sections = _config_sections()
    for cls in _config_classes():
        rows = _field_rows(cls, sections)
        for f in dataclasses.fields(cls):
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                want = "| required |"
            else:
                d = f.default if f.default is not dataclasses.MISSING else f.default_factory()
                same = dataclasses.is_dataclass(d) and d == type(d)()
                want = f"| `{type(d).__name__}()` |" if same else f"| `{d!r}` |"
            assert any(r.startswith(f"| `{f.name}` {want}") for r in rows[f.name]), (
                f"docs/config.md: {cls.__name__}.{f.name} should read '| `{f.name}` {want} ...' "
                "(the default in the code)")


def test_relative_links_in_the_docs_exist():
    """Every relative link or image in README.md and docs/*.md points at a file that exists."""
    for md in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)\)", md.read_text()):
            if "://" in target:
                continue
            assert (md.parent / target).exists(), f"{md.name}: {target} does not exist"
