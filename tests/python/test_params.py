"""Track parameter files (slabtrack.params), the error type and the band table.

None of these need the compiled core.
"""

import json
import math

import numpy as np
import pytest

from slabtrack import bands
from slabtrack.errors import ParameterError, from_core_error
from slabtrack.params import CORE_KEYS, SCHEMA, TrackSpec, load_track_file

# The flat-dict contract with slabtrack._core.TrackModel, written out independently of
# the schema so that a schema change that breaks the contract fails here.
CORE_CONTRACT_KEYS = {
    "rail.E", "rail.G", "rail.rho", "rail.A", "rail.I", "rail.kappa", "rail.loss_factor",
    "rail.model",
    "fastener.stiffness", "fastener.loss_factor", "fastener.dashpot", "fastener.positions",
    "support.type", "cell_length",
    "slab.length", "slab.E", "slab.rho", "slab.width_half", "slab.thickness", "slab.loss_factor",
    "support.stiffness_per_length", "support.loss_factor", "support.dashpot_per_length",
    "sleeper.mass", "sleeper.ballast_stiffness", "sleeper.ballast_loss_factor",
    "sleeper.ballast_dashpot",
}


def write(tmp_path, doc, name="track.json"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    return path


def error_of(doc):
    with pytest.raises(ParameterError) as info:
        TrackSpec.from_dict(doc)
    return info.value


# ----------------------------------------------------------------------------- defaults


def test_default_track_values():
    spec = TrackSpec.default()
    assert spec["rail.E"] == 205.9e9
    assert spec["rail.model"] == "timoshenko"
    assert spec["fastener.stiffness"] == 60e6
    assert spec["fastener.per_slab"] == 10
    assert spec["fastener.dashpot"] == 0.0
    assert spec["support.type"] == "separate_slabs"
    assert spec["support.dashpot_per_length"] == 0.0
    assert spec["sleeper.mass"] == 150.0
    assert spec["sleeper.ballast_stiffness"] == 1.0e8
    assert spec["sleeper.ballast_loss_factor"] == 1.0
    assert spec["sleeper.ballast_dashpot"] == 0.0
    assert spec["load.speed"] == 83.33
    assert spec.cell_length == pytest.approx(6.5, abs=1e-12)
    assert spec.fastener_positions == pytest.approx([0.3 + 0.65 * k for k in range(10)])
    assert not spec.positions_given


def test_schema_defaults_equal_the_packaged_default_file():
    # The schema table carries the defaults; the packaged file must say the same.
    assert TrackSpec.from_dict({}) == TrackSpec.default()


def test_every_schema_key_has_type_unit_and_description():
    for f in SCHEMA:
        assert f.kind and f.unit and f.description, f.key


def test_comments_are_ignored_anywhere():
    spec = TrackSpec.from_dict({"_comment": "top", "rail": {"_comment": "in a block", "E": 2.1e11},
                                "slab": {"_comment_units": "SI"}})
    assert spec["rail.E"] == 2.1e11


def test_partial_file_takes_the_other_values_from_the_defaults(tmp_path):
    spec = load_track_file(write(tmp_path, {"fastener": {"stiffness": 4e7}}))
    assert spec == TrackSpec.default().with_changes({"fastener.stiffness": 4e7})
    assert spec.source == str(tmp_path / "track.json")


def test_reference_points_of_the_default_track():
    spec = TrackSpec.default()
    assert spec.slab_middle == pytest.approx(3.225)
    assert spec.middle_midspan == pytest.approx(3.225)  # bay between 2.9 and 3.55 m
    assert spec.middle_fastener == pytest.approx(2.9)   # tie 2.9 / 3.55: the lower one


def test_cell_length_for_the_other_support_types():
    for kind in ("continuous_slab", "sleepers"):
        spec = TrackSpec.from_dict({"support": {"type": kind},
                                    "fastener": {"per_slab": 4, "spacing": 0.6,
                                                 "first_offset": 0.3}})
        assert spec.cell_length == pytest.approx(2.4)
        assert spec.fastener_positions == pytest.approx([0.3, 0.9, 1.5, 2.1])


# ----------------------------------------------------------------------------- unknown keys


def test_unknown_key_names_the_dotted_key_and_lists_the_allowed_ones():
    err = error_of({"rail": {"Young": 2e11}})
    assert err.field == "rail.Young"
    assert str(err).startswith("rail.Young: ")
    for name in ("E", "G", "rho", "A", "I", "kappa", "loss_factor", "model"):
        assert name in str(err)


def test_unknown_block():
    err = error_of({"wheel": {"mass": 600}})
    assert err.field == "wheel"
    assert "rail" in str(err) and "sleeper" in str(err)


def test_unknown_key_in_file_names_the_file(tmp_path):
    path = write(tmp_path, {"slab": {"lenght": 6.45}})
    with pytest.raises(ParameterError) as info:
        load_track_file(path)
    assert info.value.field == "slab.lenght"
    assert str(path) in str(info.value)


def test_duplicate_key_in_json_is_refused():
    with pytest.raises(ParameterError) as info:
        TrackSpec.from_json('{"rail": {"E": 2e11, "E": 2.1e11}}')
    assert info.value.field == "rail.E"


def test_invalid_json():
    with pytest.raises(ParameterError) as info:
        TrackSpec.from_json('{"rail": {"E": 2e11,}}', source="x.json")
    assert info.value.field == ""
    assert "invalid JSON in x.json" in str(info.value) and "line 1" in str(info.value)


# ----------------------------------------------------------------------------- wrong types


@pytest.mark.parametrize("key, value", [
    ("rail.E", "2.06e11"),          # string for a float
    ("rail.E", True),               # bool is not a number here
    ("rail.E", None),
    ("rail.E", [2e11]),
    ("fastener.per_slab", 10.5),    # non-integer
    ("fastener.per_slab", 10.0),    # integers only, even when integral
    ("fastener.per_slab", True),
    ("fastener.per_slab", "10"),
    ("support.type", "ballast"),    # not one of the choices
    ("rail.model", 1),
    ("fastener.positions", "0.3, 0.95"),
    ("fastener.positions", [0.3, "0.95"]),
    ("fastener.positions", [0.3, True]),
    ("fastener.positions", []),
])
def test_wrong_type_names_the_key_and_what_arrived(key, value):
    block, name = key.split(".")
    err = error_of({block: {name: value}})
    assert err.field == key
    text = str(err)
    assert text.startswith(key + ": expected ")
    assert "got " in text


def test_block_must_be_an_object():
    err = error_of({"rail": [1, 2]})
    assert err.field == "rail"


def test_document_must_be_an_object():
    with pytest.raises(ParameterError):
        TrackSpec.from_json("[1, 2]")


def test_non_finite_number_is_refused():
    # Python's json accepts NaN and Infinity although JSON does not.
    with pytest.raises(ParameterError) as info:
        TrackSpec.from_json('{"slab": {"E": NaN}}')
    assert info.value.field == "slab.E"
    with pytest.raises(ParameterError) as info:
        TrackSpec.from_json('{"load": {"speed": Infinity}}')
    assert info.value.field == "load.speed"


def test_integers_are_accepted_for_floats_and_stored_as_floats():
    spec = TrackSpec.from_dict({"fastener": {"stiffness": 40000000}})
    assert spec["fastener.stiffness"] == 4e7 and isinstance(spec["fastener.stiffness"], float)


# ----------------------------------------------------------------------------- cross-checks


def test_positions_outside_the_slab():
    err = error_of({"fastener": {"positions": [0.3, 3.0, 6.46]}})   # slab is 6.45 m long
    assert err.field == "fastener.positions"
    assert "slab.length" in str(err)


def test_derived_positions_outside_the_slab():
    err = error_of({"fastener": {"per_slab": 11}})   # last one at 0.3 + 10*0.65 = 6.8 m
    assert err.field == "fastener.positions"
    assert "derived" in str(err)


def test_negative_position():
    assert error_of({"fastener": {"positions": [-0.1, 1.0]}}).field == "fastener.positions"


def test_position_at_the_slab_end_is_allowed_for_separate_slabs():
    spec = TrackSpec.from_dict({"fastener": {"positions": [0.0, 6.45]}})
    assert spec.fastener_positions == (0.0, 6.45)


def test_positions_must_lie_in_the_open_cell_for_continuous_slab():
    doc = {"support": {"type": "continuous_slab"},
           "fastener": {"per_slab": 2, "spacing": 0.65, "positions": [0.3, 1.3]}}
    err = error_of(doc)
    assert err.field == "fastener.positions" and "cell_length" in str(err)


def test_positions_must_increase():
    assert error_of({"fastener": {"positions": [1.0, 0.5]}}).field == "fastener.positions"
    assert error_of({"fastener": {"positions": [1.0, 1.0]}}).field == "fastener.positions"


def test_positions_set_the_number_of_fasteners():
    spec = TrackSpec.from_dict({"fastener": {"positions": [0.5, 2.0, 4.0]}})
    assert spec["fastener.per_slab"] == 3
    assert spec.positions_given
    err = error_of({"fastener": {"positions": [0.5, 2.0, 4.0], "per_slab": 4}})
    assert err.field == "fastener.positions"


@pytest.mark.parametrize("key, value", [
    ("slab.gap", -0.01),
    ("fastener.spacing", 0.0),
    ("fastener.spacing", -0.65),
    ("fastener.per_slab", 0),
    ("slab.length", 0.0),
    ("load.speed", -1.0),
])
def test_range_checks(key, value):
    block, name = key.split(".")
    err = error_of({block: {name: value}})
    assert err.field == key


# ----------------------------------------------------------------------------- with_changes


def test_with_changes():
    base = TrackSpec.default()
    soft = base.with_changes({"fastener.stiffness": 4e7, "rail.model": "euler"})
    assert soft["fastener.stiffness"] == 4e7 and soft["rail.model"] == "euler"
    assert base["fastener.stiffness"] == 60e6            # the original is unchanged
    assert soft.with_changes({"fastener.stiffness": 60e6, "rail.model": "timoshenko"}) == base


def test_with_changes_accepts_numpy_scalars():
    spec = TrackSpec.default().with_changes({"fastener.per_slab": np.int64(9),
                                             "fastener.stiffness": np.float64(5e7)})
    assert spec["fastener.per_slab"] == 9 and type(spec["fastener.per_slab"]) is int
    assert type(spec["fastener.stiffness"]) is float


def test_with_changes_checks_like_a_file():
    base = TrackSpec.default()
    with pytest.raises(ParameterError) as info:
        base.with_changes({"fastener.stifness": 4e7})
    assert info.value.field == "fastener.stifness" and "fastener.stiffness" in str(info.value)
    with pytest.raises(ParameterError) as info:
        base.with_changes({"fastener.per_slab": 2.5})
    assert info.value.field == "fastener.per_slab"
    with pytest.raises(ParameterError) as info:
        base.with_changes({"cell_length": 7.0})
    assert info.value.field == "cell_length" and "derived" in str(info.value)


def test_with_changes_positions():
    base = TrackSpec.default()
    three = base.with_changes({"fastener.positions": [1.0, 3.0, 5.0]})
    assert three["fastener.per_slab"] == 3
    back = three.with_changes({"fastener.positions": None, "fastener.per_slab": 10})
    assert back == base
    with pytest.raises(ParameterError):
        three.with_changes({"fastener.per_slab": 4})  # disagrees with the explicit positions


def test_spec_is_immutable():
    spec = TrackSpec.default()
    with pytest.raises(TypeError):
        spec.data["rail"]["E"] = 1.0
    with pytest.raises(AttributeError):
        spec.data = {}
    d = spec.to_dict()
    d["rail"]["E"] = 1.0
    assert spec["rail.E"] == 205.9e9
    assert hash(spec) == hash(TrackSpec.default())


# ----------------------------------------------------------------------------- exports


def test_flat_dict_has_every_core_key():
    flat = TrackSpec.default().to_flat()
    assert set(flat) == CORE_CONTRACT_KEYS
    assert set(CORE_KEYS) == CORE_CONTRACT_KEYS
    assert flat["cell_length"] == pytest.approx(6.5)
    assert flat["fastener.positions"] == pytest.approx([0.3 + 0.65 * k for k in range(10)])
    assert isinstance(flat["fastener.positions"], list)
    for key, value in flat.items():
        if key in ("rail.model", "support.type"):
            assert isinstance(value, str)
        elif key != "fastener.positions":
            assert type(value) is float and math.isfinite(value), key


def test_flat_dict_for_sleepers_uses_per_slab_times_spacing():
    flat = TrackSpec.from_dict({"support": {"type": "sleepers"},
                                "fastener": {"per_slab": 1, "first_offset": 0.0}}).to_flat()
    assert flat["support.type"] == "sleepers"
    assert flat["cell_length"] == pytest.approx(0.65)
    assert flat["fastener.positions"] == [0.0]


@pytest.mark.parametrize("changes", [
    {},
    {"fastener.positions": [0.2, 1.0, 2.5, 6.0], "support.dashpot_per_length": 8.3e4},
    {"support.type": "sleepers", "fastener.per_slab": 2, "sleeper.mass": 140.0},
])
def test_round_trip_to_json(tmp_path, changes):
    spec = TrackSpec.default().with_changes(changes)
    path = write(tmp_path, spec.to_json())
    again = load_track_file(path)
    assert again == spec
    assert again.to_flat() == spec.to_flat()
    doc = json.loads(spec.to_json())
    assert set(doc) - {"_comment"} == {"rail", "fastener", "slab", "support", "sleeper", "load"}
    assert ("positions" in doc["fastener"]) == spec.positions_given


# ----------------------------------------------------------------------------- errors


def test_error_message_names_field_expected_and_got():
    err = ParameterError("fastener.stiffness", "a number in N/m", "60e6")
    assert err.field == "fastener.stiffness"
    assert str(err) == "fastener.stiffness: expected a number in N/m, got '60e6' (str)"
    assert isinstance(err, ValueError)


def test_from_core_error_takes_the_field_before_the_first_colon():
    class CoreError(ValueError):
        pass

    err = from_core_error(CoreError("slab.E: expected a finite value > 0 Pa, got -1: really"))
    assert isinstance(err, ParameterError)
    assert err.field == "slab.E"
    assert str(err) == "slab.E: expected a finite value > 0 Pa, got -1: really"
    assert from_core_error(CoreError("no field here")).field == ""


# ----------------------------------------------------------------------------- bands


def test_en15461_band_table():
    t = bands.EN15461_BANDS
    assert len(t) == 18
    assert t.nominal.tolist() == [100, 125, 160, 200, 250, 315, 400, 500, 630, 800, 1000, 1250,
                                  1600, 2000, 2500, 3150, 4000, 5000]
    assert t.centre[10] == pytest.approx(1000.0)
    assert t.centre == pytest.approx(1000.0 * 10.0 ** (np.arange(-10, 8) / 10.0))
    assert t.upper[:-1] == pytest.approx(t.lower[1:])           # contiguous
    assert np.all(np.abs(t.nominal / t.centre - 1.0) < 0.02)    # nominal is close to exact


def test_band_lookup():
    assert bands.band_index(1000.0) == 0
    found = bands.bands_containing([100.0, 125.0, 158.49, 110.0])
    assert found.nominal.tolist() == [100.0, 125.0, 160.0, 100.0]
    assert bands.third_octave_bands(10, 20000).nominal[[0, -1]].tolist() == [10.0, 20000.0]
