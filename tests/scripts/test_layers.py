"""The house's dependency direction (docs/design.md): each folder's C++ files include only
project headers from the folders below it. ctest runs this with the other script tests."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]

# folder -> the project folders its sources may include (itself included), as docs/design.md
# draws them.
ALLOWED = {
    "simd": {"simd"},
    "io": {"io"},
    "nn": {"nn", "simd", "io"},
    "maps": {"maps", "simd", "io"},
    "batch_env": {"batch_env", "maps", "simd"},
    "mas": {"mas", "nn", "batch_env", "simd"},
    "app": {"app", "mas", "nn", "batch_env", "maps", "simd", "io"},
    "python": {"python", "app", "mas", "nn", "batch_env", "maps", "simd", "io"},
}
PROJECT = set(ALLOWED) | {"tests", "bench", "fuzz"}
INCLUDE = re.compile(r'^\s*#\s*include\s+"([a-z_0-9]+)/', re.M)


def includes(folder):
    """(file, included folder) for every project include in folder's C++ files."""
    for path in sorted((ROOT / folder).rglob("*")):
        if path.suffix in (".cpp", ".hpp", ".h", ".cc"):
            for target in INCLUDE.findall(path.read_text()):
                if target in PROJECT:
                    yield path.relative_to(ROOT), target


@pytest.mark.parametrize("folder", sorted(ALLOWED))
def test_a_folder_includes_only_the_folders_below_it(folder):
    upward = [f"{path} includes {target}/" for path, target in includes(folder) if target not in ALLOWED[folder]]
    assert not upward, "\n".join(upward)


def test_the_check_sees_the_includes_it_checks():
    # The learner does include the networks and the environments: a pattern that matched
    # nothing would pass every folder.
    assert {target for _, target in includes("mas")} == {"mas", "nn", "batch_env", "simd"}


def test_the_environment_contract_includes_no_environment():
    # batch_env.hpp (the contract) and params.hpp (typed keys) know no environment; the
    # registry is the one file that includes them all.
    for name in ("batch_env.hpp", "batch_env.cpp", "params.hpp", "params.cpp"):
        text = (ROOT / "batch_env" / name).read_text()
        own = re.findall(r'^\s*#\s*include\s+"batch_env/([a-z_0-9]+)\.hpp"', text, re.M)
        assert set(own) <= {"batch_env", "params"}, f"batch_env/{name} includes {own}"
    registry = (ROOT / "batch_env" / "registry.cpp").read_text()
    assert all(f'"batch_env/{env}.hpp"' in registry for env in ("toyhop", "halfcheetah", "reach", "car"))
