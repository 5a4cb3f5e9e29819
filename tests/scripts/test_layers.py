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
    "maps": {"maps", "simd"},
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
