"""scripts/repeats, the duplicate-code finder scripts/test runs: it finds a block written
twice, merges overlapping windows, ignores comments and boilerplate, and passes the
production folders."""

import importlib.machinery
import importlib.util
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
loader = importlib.machinery.SourceFileLoader("repeats", str(ROOT / "scripts" / "repeats"))
spec = importlib.util.spec_from_loader("repeats", loader)
repeats = importlib.util.module_from_spec(spec)
loader.exec_module(repeats)

BLOCK = "".join(f"  total += weight[{k}] * x[{k}];\n" for k in range(8))


def test_a_block_written_twice_is_one_repeat_of_its_length(tmp_path):
    a, b = tmp_path / "a.cpp", tmp_path / "b.cpp"
    a.write_text("int f() {\n" + BLOCK + "}\n")
    # The same block with other comments and spacing is still the same code.
    b.write_text("// other\nint g() {\n" + BLOCK.replace("  total", "      total").replace(";", ";  // c") + "}\n")
    (block,) = repeats.find_repeats([a, b], 6)
    assert block[0] == a and block[1:3] == (2, 9) and block[3] == b and block[4:6] == (3, 10)
    assert block[6] == 8


def test_boilerplate_and_short_blocks_are_not_repeats(tmp_path):
    head = "#include <x>\nnamespace m {\nusing a::b;\nusing a::c;\nusing a::d;\nusing a::e;\n"
    overrides = "".join(f"  void f{k}() override;\n" for k in range(6))
    (tmp_path / "a.hpp").write_text(head + overrides + "int x = 1;\n")
    (tmp_path / "b.hpp").write_text(head + overrides + "int y = 2;\n")
    assert repeats.find_repeats(sorted(tmp_path.iterdir()), 6) == []
    (tmp_path / "c.cpp").write_text(BLOCK[: BLOCK.index("[5]") - 20])
    (tmp_path / "d.cpp").write_text(BLOCK[: BLOCK.index("[5]") - 20])
    assert repeats.find_repeats(sorted(tmp_path.iterdir()), 6) == []


def test_the_production_folders_repeat_nothing():
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "repeats")], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
