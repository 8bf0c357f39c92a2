from __future__ import annotations

import compileall
import importlib.util
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

# CI gets the same examples every run (a red CI must mean a change broke something); local
# runs draw new ones, which is how new bugs are found.
settings.register_profile("ci", derandomize=True)

# The derivative cache starts empty for every test session (and never touches the user's),
# but the compiled engine is kept across sessions (it takes a minute to compile, and its folder
# is keyed on its sources, so it cannot be stale): under NUMBA_CACHE_DIR, set before numba
# is imported, in the user's cache.
if "NUMBA_CACHE_DIR" not in os.environ:
    from escortctl.files import cache_root

    _root = cache_root()
    if _root is not None:
        os.environ["NUMBA_CACHE_DIR"] = str(_root / "tests")
os.environ["ESCORTCTL_CACHE"] = tempfile.mkdtemp(prefix="escortctl-test-cache-")
# A first `escortctl run` on a machine without the compiled kernel runs on numpy while the
# kernel compiles in the background; tests that run the CLI expect the engine they ask for.
os.environ["ESCORTCTL_BACKGROUND_COMPILE"] = "0"
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parent.parent


def pytest_configure(config: pytest.Config) -> None:
    """Compile the kernel's two variants in two background processes as the session starts
    (the controller's, not each xdist worker's): on a fresh machine they compile on the two
    cores while the first tests that need the kernel wait for its lock, then load it
    (``python -m escortctl.engine.warm [--every-core]``); with the cache warm they only load
    it."""
    if hasattr(config, "workerinput") or config.option.collectonly or config.option.help:
        return
    if sys.dont_write_bytecode:
        # PYTHONDONTWRITEBYTECODE (set on some CI machines) and an editable install, which
        # compiles nothing: every process the suite starts (its workers, about 150 commands
        # and sweep workers) would compile escortctl's sources again, 12-16 % of the
        # command-line tests' time. Write the bytecode once, as an install does.
        compileall.compile_dir(ROOT / "escortctl", quiet=2)
    if importlib.util.find_spec("numba") is None:
        return
    config.stash[_WARMER] = [subprocess.Popen(
        [sys.executable, "-m", "escortctl.engine.warm", *variant],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for variant in ([], ["--every-core"])]


def pytest_unconfigure(config: pytest.Config) -> None:
    """Stop the background compiles if they still run (a short selection of tests)."""
    for warmer in config.stash.get(_WARMER, []):
        if warmer.poll() is None:
            warmer.terminate()
            warmer.wait()


_WARMER = pytest.StashKey[list[subprocess.Popen]]()
SCENARIOS = sorted((ROOT / "scenarios").rglob("*.yaml"))
PAPER = ROOT / "scenarios" / "paper"


def twisted_ring_start() -> list[str]:
    """ring-6 on the circle with every edge a further 60 degrees off (winding +1): r1 and r4,
    r2 and r5, r3 and r6 share a bearing (the wrapped law keeps it so: tests/test_twists.py;
    continuous bearings unwind it: tests/test_bearings.py)."""
    settings = []
    for k in range(6):
        phi = -2 * math.pi * 2 * k / 6 + 0.05 * (-1) ** k
        settings += [f"robots.{k}.x={8 + 3 * math.cos(phi):.4f}",
                     f"robots.{k}.y={3 * math.sin(phi):.4f}",
                     f"robots.{k}.theta={phi + math.pi / 2:.4f}"]
    return [*settings, "estimation.initial=[8, 0]"]


@pytest.fixture
def case4_text() -> str:
    """The scenario example of the format's specification (issue #2), exactly as written."""
    return (ROOT / "tests" / "data" / "issue-example.yaml").read_text()


def state_dict(message: bytes, encoding: str, schema_data: bytes = b"") -> dict:
    """An ``/escort/state`` message as the JSON contract's dict, from either encoding (a
    protobuf one through ``google.protobuf``'s own parser, not escortctl's decoder)."""
    import json

    if encoding == "json":
        return json.loads(message)
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from google.protobuf.json_format import MessageToDict

    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("escortctl.State"))
    return MessageToDict(cls.FromString(message), preserving_proto_field_name=True,
                         always_print_fields_with_no_presence=True)


class StateDecoderFactory:
    """An ``mcap`` decoder factory: ``/escort/state`` (schema ``escortctl.State``, JSON or
    protobuf) as dicts; put it before ``mcap_protobuf``'s, which decodes the rest."""

    def decoder_for(self, message_encoding: str, schema: object) -> object:
        name = getattr(schema, "name", "")
        if message_encoding == "json" or (message_encoding == "protobuf"
                                          and name == "escortctl.State"):
            data = getattr(schema, "data", b"")
            return lambda message: state_dict(message, message_encoding, data)
        return None


#: Test modules that never run the compiled kernel, scheduled first: on a fresh machine the
#: kernel compiles in the background for about a minute, and tests that need it wait for
#: its lock, so a worker with these to run is not idle meanwhile.
WITHOUT_THE_KERNEL = ("test_bad_corpus", "test_expression_properties", "test_expressions",
                      "test_graph", "test_kernel_primitives", "test_laws", "test_lint",
                      "test_python_api_doc", "test_singular", "test_validation",
                      "test_yaml_properties", "test_docs")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put the modules of :data:`WITHOUT_THE_KERNEL` first (a stable sort: the same order
    in every xdist worker, as its scheduler requires)."""
    items.sort(key=lambda item: item.module.__name__.rsplit(".", 1)[-1]
               not in WITHOUT_THE_KERNEL)
