"""The committed URDFs of the built-in plants are exactly what plants/models/generate.py writes."""

from __future__ import annotations

from pathlib import Path

from plants.models import generate

MODELS = Path(generate.__file__).parent


def test_models_match_generator():
    expected = generate.files()
    committed = {path.name: path.read_text() for path in MODELS.glob("*.urdf")}
    assert sorted(committed) == sorted(expected), "run `python -m plants.models.generate` (files added or removed)"
    for name, text in expected.items():
        assert committed[name] == text, f"{name} differs from generate.py; run `python -m plants.models.generate`"
