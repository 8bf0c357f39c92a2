"""Property tests of the YAML loader and the whole validation on arbitrary input."""

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from escortctl import scenario
from escortctl.scenario import yamlio
from escortctl.scenario.errors import ScenarioError

PIECES = [*"abc xyz:{}[]-&*!|>#'\"\n\t,.?%@`019=<", "!!python/object/apply:os.system", "<<",
          "name: ", "robots:", "&a ", "*a", "---\n"]
YAMLISH = st.lists(st.sampled_from(PIECES), max_size=120).map("".join)
SETTINGS = settings(max_examples=400, deadline=1000,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.text(max_size=400) | YAMLISH)
def test_loader_raises_only_its_own_error(text):
    try:
        yamlio.parse(text, "x.yaml")
    except ScenarioError as exc:
        assert all("\n" not in str(issue) for issue in exc.issues)


@SETTINGS
@given(st.binary(max_size=400) | YAMLISH.map(str.encode))
def test_validation_of_arbitrary_bytes_raises_only_its_own_error(raw):
    try:
        scenario.load_bytes(raw, "x.yaml")
    except ScenarioError as exc:
        assert exc.issues


def test_python_tags_never_run(tmp_path):
    marker = tmp_path / "ran"
    for text in (f"name: !!python/object/apply:os.system ['touch {marker}']\n",
                 f"h: !!python/object/apply:os.system\n  args: ['touch {marker}']\n",
                 "x: !!python/name:os.system\n"):
        try:
            scenario.load_bytes(text.encode(), "x.yaml")
        except ScenarioError as exc:
            assert "could not determine a constructor" in str(exc) or "tag" in str(exc)
        else:
            raise AssertionError("a python tag was accepted")
    assert not Path(marker).exists()
