"""JSON input files: a missing or malformed file is named, with what it was for."""

from __future__ import annotations

import pytest

from histmuscle.experiments.insitu import InSituMuscle
from histmuscle.model.contact import ContactParams
from histmuscle.model.excitations import ExcitationPattern


@pytest.mark.parametrize(
    "load, what",
    [
        (ExcitationPattern.from_json, "excitation file"),
        (ContactParams.from_json, "contact parameter file"),
        (InSituMuscle.from_json, "muscle file"),
    ],
)
def test_missing_or_malformed_json_is_named(tmp_path, load, what):
    with pytest.raises(FileNotFoundError, match=f"{what} .*none.json not found"):
        load(tmp_path / "none.json")
    path = tmp_path / "broken.json"
    path.write_text('{"fmax_N": [')
    with pytest.raises(ValueError, match=f"{what} .*broken.json is not valid JSON"):
        load(path)
