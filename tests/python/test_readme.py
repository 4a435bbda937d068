"""The README's "Use it from C++" and "Use it from Python" listings are the example files
that the suite builds and runs (examples/), character for character."""

import os
import pathlib
import re

import pytest

SOURCE = pathlib.Path(os.environ.get("TERRAFE_SOURCE_DIR", pathlib.Path(__file__).resolve().parents[2]))


def _section(title):
    text = (SOURCE / "README.md").read_text()
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## )", text, re.S | re.M)
    assert match, f"README.md has no section '## {title}'"
    return match.group(1)


def _block(section, language):
    blocks = re.findall(rf"^```{language}\n(.*?)^```$", section, re.S | re.M)
    assert len(blocks) == 1, f"expected one ```{language} block, found {len(blocks)}"
    return blocks[0]


@pytest.mark.parametrize(
    "title, language, path",
    [
        ("Use it from C++", "cpp", "examples/cpp/drive_on_ice.cpp"),
        ("Use it from C++", "cmake", "examples/cpp/CMakeLists.txt"),
        ("Use it from Python", "python", "examples/python/quickstart.py"),
    ],
)
def test_readme_listing_is_the_example_file(title, language, path):
    assert _block(_section(title), language) == (SOURCE / path).read_text()
