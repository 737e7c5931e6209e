"""The documents stay true to the code: the parameter table of the user guide is the schema's."""
import pathlib

from slabtrack.params import schema_table

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_user_guide_parameter_table_is_the_schema():
    guide = (ROOT / "docs" / "user_guide.md").read_text()
    assert schema_table().strip() in guide, "regenerate the table in docs/user_guide.md from params.schema_table()"


def test_readme_layout_names_existing_paths():
    readme = (ROOT / "README.md").read_text()
    layout = readme.split("## Layout", 1)[1]
    for token in ("fmu_src/core/", "fmu_src/python/", "python_harness/slabtrack/", "tests/cpp/", "tests/python/",
                  "benchmarks/", "docs/", ".ci/run"):
        assert token in layout
        assert (ROOT / token.rstrip("/")).exists(), token
