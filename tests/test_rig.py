"""The shipped paper rig and the validation of rig files."""

import math

import pytest

from offline_model.rig import PAPER_RIG, RigError, load_rig, rig_from_table

PAPER_TEXT = PAPER_RIG.read_text(encoding="utf-8")


def write(tmp_path, text):
    path = tmp_path / "rig.toml"
    path.write_text(text, encoding="utf-8")
    return path


def edited(old, new):
    assert old in PAPER_TEXT
    return PAPER_TEXT.replace(old, new, 1)


def test_paper_rig_has_the_papers_initial_data_in_si():
    rig = load_rig()
    assert rig.pair.teeth == (30, 30)
    assert rig.pair.module == pytest.approx(2.5e-3)
    assert rig.pair.face_width == pytest.approx(10e-3)
    assert rig.speed_rpm == 1487.0
    assert rig.speed == pytest.approx(1487 * math.pi / 30)
    assert rig.mesh_frequency == pytest.approx(743.5)
    assert rig.bearing_clearance == pytest.approx(10e-6)
    assert rig.accelerometer.f_hi == 15000.0
    assert rig.ae_sensor.resonance == 75000.0
    assert len(rig.digest) == 64 and rig.source == str(PAPER_RIG)


def test_absent_load_torque_is_where_the_motor_curve_runs_at_the_rigs_speed():
    rig = load_rig()
    assert rig.load_torque == pytest.approx(rig.motor_torque(rig.speed))
    assert 1.0 < rig.load_torque < 1.5  # 0.87 % slip on a 1.1 kW motor


def test_an_explicit_load_torque_is_kept(tmp_path):
    text = edited("speed_rpm = 1487.0", "speed_rpm = 1487.0\nload_torque_Nm = 3.0")
    assert load_rig(write(tmp_path, text)).load_torque == 3.0


@pytest.mark.parametrize("old, new, key", [
    ("z1 = 30 ", "z1 = -30 ", "geometry.z1"),
    ("module_mm = 2.5", "module_mm = 0", "geometry.module_mm"),
    ("module_mm = 2.5", "module_mm = \"2.5\"", "geometry.module_mm"),
    ("addendum = 1.0", "addendum = 0.4", "geometry.addendum"),
    ("restitution = 0.8", "restitution = 1.8", "bearings.restitution"),
    ("restitution = 0.8", "restitutoin = 0.8", "bearings.restitutoin"),
    ("kind = \"kloss\"", "kind = \"diesel\"", "motor.kind"),
    ("speed_rpm = 1487.0", "speed_rpm = 1510.0", "operation.speed_rpm"),
    ("speed_rpm = 1487.0", "speed_rpm = 1487.0\nload_torque_Nm = 40.0",
     "operation.load_torque_Nm"),
    ("[housing]\n", "[housing]\nmass_kg = 1.0\n", None),
    ("grid_speed_rpm = [1041.0, 1264.0, 1487.0]", "grid_speed_rpm = [1041.0, 900.0]",
     "operation.grid_speed_rpm[1]"),
    ("grid_speed_rpm = [1041.0, 1264.0, 1487.0]", "grid_speed_rpm = [1041.0, \"fast\"]",
     "operation.grid_speed_rpm[1]"),
    ("grid_load_torque_Nm = [1.01, 1.26, 1.51]", "grid_load_torque_Nm = [-1.0, 1.26]",
     "operation.grid_load_torque_Nm[0]"),
    ("grid_load_torque_Nm = [1.01, 1.26, 1.51]", "grid_load_torque_Nm = [1.0, 20.0]",
     "operation.grid_load_torque_Nm[1]"),  # past the motor's breakdown torque
    ("torque_f_hi_hz = 1000.0", "torque_f_hi_hz = 0.0", "sensors.torque_f_hi_hz"),
    ("shaft1_g_mm = 40.0", "shaft1_g_mm = -40.0", "imbalance.shaft1_g_mm"),
    ("loss_factor = 0.01", "loss_factor = 0.0", "acoustic_emission.loss_factor"),
    ('"housing.mass_kg" = [1.5, 3.0]', '"housing.mass_kg" = [3.0, 1.5]',
     "uncertainty.housing.mass_kg"),
    ('"housing.mass_kg" = [1.5, 3.0]', '"housing.mass_kg" = [1.5]',
     "uncertainty.housing.mass_kg"),
    ('"housing.mass_kg" = [1.5, 3.0]', '"housing.mass" = [1.5, 3.0]',
     "uncertainty.housing.mass"),
    ('"housing.mass_kg" = [1.5, 3.0]', '"motor.kind" = [1.5, 3.0]',
     "uncertainty.motor.kind"),
    ('"gears.mesh_damping_ratio" = [0.03, 0.10]', '"gears.mesh_damping_ratio" = [0.03, 2.0]',
     "gears.mesh_damping_ratio"),  # an end the key itself refuses
])
def test_bad_values_are_refused_naming_file_and_key(tmp_path, old, new, key):
    path = write(tmp_path, edited(old, new))
    with pytest.raises(RigError) as err:
        load_rig(path)
    assert str(path) in str(err.value)
    if key is not None:
        assert err.value.key == key
        assert f"key '{key}'" in str(err.value)


def test_contact_ratio_below_one_is_explained(tmp_path):
    with pytest.raises(RigError, match=r"contact ratio 0\.\d+ < 1"):
        load_rig(write(tmp_path, edited("addendum = 1.0", "addendum = 0.4")))


def test_missing_section_and_missing_file(tmp_path):
    start = PAPER_TEXT.index("[load]")
    end = PAPER_TEXT.index("[sensors]")
    with pytest.raises(RigError) as err:
        load_rig(write(tmp_path, PAPER_TEXT[:start] + PAPER_TEXT[end:]))
    assert err.value.key == "load"
    with pytest.raises(RigError, match="file not found"):
        load_rig(tmp_path / "nowhere.toml")


def test_a_table_validates_like_a_file():
    import tomllib

    table = tomllib.loads(PAPER_TEXT)
    del table["sensors"]  # every sensor value has a default
    rig = rig_from_table(table, "mine")
    assert rig.accelerometer.noise_rms == 0.0 and rig.ae_sensor.q == 4.0
    table["geometry"]["z2"] = 7
    with pytest.raises(RigError, match="geometry.z2"):
        rig_from_table(table, "mine")


def test_paper_rig_names_its_operating_grid_and_torque_flange():
    rig = load_rig()
    assert rig.grid_speed_rpm == (1041.0, 1264.0, 1487.0)  # 0.70, 0.85, 1.00 × nominal
    assert [round(t / rig.load_torque, 1) for t in rig.grid_load_torque] == [0.8, 1.0, 1.2]
    assert (rig.torque_sensor.f_hi, rig.torque_sensor.noise_rms) == (1000.0, 5e-3)


def test_a_rig_without_a_grid_has_empty_axes(tmp_path):
    text = edited("grid_speed_rpm = [1041.0, 1264.0, 1487.0]\n", "")
    text = text.replace("grid_load_torque_Nm = [1.01, 1.26, 1.51]\n", "")
    rig = load_rig(write(tmp_path, text))
    assert rig.grid_speed_rpm == () and rig.grid_load_torque == ()


def test_driven_at_runs_the_rig_on_its_speed_controlled_drive():
    rig = load_rig()
    driven = rig.driven_at(1100, 1.5)
    assert (driven.motor_kind, driven.speed_rpm, driven.load_torque) == ("speed_control",
                                                                        1100.0, 1.5)
    assert driven.speed_gain == rig.speed_gain and rig.motor_kind == "kloss"


def test_the_paper_rig_ranges_what_it_assumes_and_varies_from_its_file():
    rig = load_rig()
    ranges = {r.key: r for r in rig.uncertainty}
    for key in ("operation.load_torque_Nm", "housing.mass_kg", "housing.stiffness_N_m",
                "gears.mesh_damping_ratio", "housing.damping_ratio", "shafts.damping_ratio",
                "bearings.hertz_stiffness"):
        assert key in ranges
    stiff = ranges["housing.stiffness_N_m"]
    assert (stiff.low, stiff.high, stiff.log) == (1e8, 1e9, True)
    assert stiff.at(0.5) == pytest.approx(math.sqrt(1e8 * 1e9))
    varied = rig.varied({"housing.stiffness_N_m": 4e8, "operation.load_torque_Nm": 2.0})
    assert (varied.housing_stiffness, varied.load_torque) == (4e8, 2.0)
    assert varied.digest == rig.digest and rig.housing_stiffness == 2e8  # the rig is kept
    with pytest.raises(RigError, match="housing.stiffness_N_m"):
        rig.varied({"housing.stiffness_N_m": -1.0})


def test_the_paper_rig_has_a_residual_unbalance_and_a_contact_emission():
    rig = load_rig()
    assert rig.unbalance1 == pytest.approx(40e-6) and rig.unbalance2 == pytest.approx(40e-6)
    assert rig.unbalance_phase2 == pytest.approx(math.pi / 2)
    assert rig.emission.friction == 0.3 and rig.emission.housing_mass == rig.housing_mass
    assert rig.emission.gear_mass == rig.mass1
