"""docs/cli.md is the parser's own reference: regenerated here, it must equal the file."""

from pathlib import Path

from ragstereo.cli import build_parser
from ragstereo.cli.reference import markdown

PAGE = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def test_the_cli_page_is_current():
    assert PAGE.read_text() == markdown(), "regenerate: python -m ragstereo.cli.reference > docs/cli.md"


def test_the_cli_page_names_every_command_and_option():
    text = markdown()
    parser = build_parser()
    commands = next(a for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict)).choices
    for name, command in commands.items():
        assert f"## `ragstereo {name}`" in text
        for action in command._actions:
            for flag in action.option_strings if "-h" not in action.option_strings else ():
                assert f"`{flag}`" in text, (name, flag)


def test_the_parsers_preset_names_are_the_presets():
    from ragstereo.cli.common import PRESET_NAMES
    from ragstereo.continual.presets import PRESETS

    assert PRESET_NAMES == tuple(PRESETS)


def test_the_parsers_source_and_curriculum_names_are_the_real_ones():
    from ragstereo.cli.common import CURRICULUM_NAMES, SOURCE_NAMES
    from ragstereo.continual.pretrain import CURRICULA
    from ragstereo.data.benchmarks import PRETRAINING_SOURCES

    assert SOURCE_NAMES == PRETRAINING_SOURCES and CURRICULUM_NAMES == tuple(CURRICULA)


def test_the_parsers_study_names_are_the_studies():
    from ragstereo.analysis.studies import STUDIES
    from ragstereo.cli.common import STUDY_NAMES

    assert STUDY_NAMES == STUDIES


def test_the_command_line_parses_without_torch():
    import subprocess
    import sys

    heavy = ("torch", "numpy", "matplotlib", "cv2", "ragstereo.analysis.studies")  # each costs a command's start-up
    code = f"import sys, ragstereo.cli; ragstereo.cli.build_parser(); print([m for m in {heavy} if m in sys.modules])"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() \
        == "[]"
