"""Every folder of modules is a package that a (non-editable) install ships."""

from pathlib import Path

import setuptools

ROOT = Path(__file__).resolve().parents[1]


def test_every_module_folder_is_found_by_the_package_finder():
    found = set(setuptools.find_packages(str(ROOT), include=["torchmocap*"]))
    folders = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "torchmocap").rglob("*.py")
               if "__pycache__" not in p.parts}
    assert folders <= found, f"not shipped: {sorted(folders - found)}"
