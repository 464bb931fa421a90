"""A hostile corpus (tests/hostile/): every file is wrong in one way a careless or malicious user could
make it. Each must end its command with exit code 2, a message naming the file and a fix, no traceback
and nothing written. Scenarios go through ``vtsgen simulate``, topologies through ``vtsgen derive`` and
``vtsgen generate``."""

from pathlib import Path

import pytest

from runtime.cli import main

CORPUS = Path(__file__).parent / "hostile"
FILES = sorted(CORPUS.glob("*.toml"))
KEYS = {  # file: the key path (or, for a file that is not a table, the words) its message must name
    'scenario_binary': 'is not UTF-8 text',
    'scenario_carbody_points_nan': 'output.carbody_points[0]',
    'scenario_carbody_points_off_the_car': 'output.carbody_points[0]',
    'scenario_carbody_points_text': 'output.carbody_points',
    'scenario_contact_wheel_radius_tiny': 'contact.wheel_radius',
    'scenario_dt_text': 'solver.dt',
    'scenario_dt_tiny': 'solver.duration',
    'scenario_duration_huge': 'solver.duration',
    'scenario_empty': 'train: is missing',
    'scenario_every_fraction': 'output.every',
    'scenario_every_zero': 'output.every',
    'scenario_irregularity_amplitude_huge': 'irregularity.amplitude',
    'scenario_irregularity_array': 'irregularity: must be a table',
    'scenario_irregularity_device': 'irregularity.file',
    'scenario_irregularity_file_empty_name': 'irregularity.file',
    'scenario_irregularity_psd_bad_counts': 'irregularity.components',
    'scenario_irregularity_zero_wavelength': 'irregularity.wavelength',
    'scenario_mass_per_length_tiny': 'track.mass_per_length',
    'scenario_newmark_beta_huge': 'solver.beta',
    'scenario_newmark_gamma_large': 'solver.gamma',
    'scenario_nul_bytes': 'is not valid TOML',
    'scenario_only_comments': 'train: is missing',
    'scenario_parameter_control_characters': 'parameters.',
    'scenario_parameter_mass_tiny': 'parameters."china_star_power_car.carbody.mass"',
    'scenario_parameter_text': 'parameters."china_star_power_car.carbody.mass"',
    'scenario_parameter_without_vehicle': 'parameters."mass"',
    'scenario_parameters_not_a_table': 'parameters: must be a table',
    'scenario_probes_infinite': 'output.probes[0]',
    'scenario_probes_nested': 'output.probes',
    'scenario_probes_text': 'output.probes',
    'scenario_speed_array': 'train.speed_kmh',
    'scenario_speed_bool': 'train.speed_kmh',
    'scenario_speed_huge_integer': 'is not valid TOML',
    'scenario_speed_inf': 'train.speed_kmh',
    'scenario_speed_negative': 'train.speed_kmh',
    'scenario_speed_table': 'train.speed_kmh',
    'scenario_speed_text': 'train.speed_kmh',
    'scenario_start_nan': 'train.start',
    'scenario_track_fe_mesh_too_fine': 'track.element_size',
    'scenario_track_fe_no_layers': 'track.layers',
    'scenario_track_length_huge': 'track.length',
    'scenario_track_length_zero': 'track.length',
    'scenario_track_model_case': 'track.model',
    'scenario_track_modes_dense_start': 'track.modes',
    'scenario_track_modes_float': 'track.modes',
    'scenario_track_modes_millions': 'track.modes',
    'scenario_track_not_a_table': 'train.track',
    'scenario_unknown_table': 'foo: is not a known key',
    'scenario_unstable_newmark': 'solver.beta',
    'scenario_utf16': 'is not UTF-8 text',
    'scenario_vehicles_a_string': 'train.vehicles',
    'scenario_vehicles_device': 'train.vehicles[0]',
    'scenario_vehicles_empty': 'train.vehicles',
    'scenario_vehicles_folder': 'train.vehicles[0]',
    'scenario_vehicles_long_name': 'train.vehicles[0]',
    'scenario_vehicles_numbers': 'train.vehicles',
    'scenario_vehicles_path_traversal': 'train.vehicles[0]',
    'scenario_vehicles_thousands': 'train.vehicles',
    'scenario_window_nan': 'output.window',
    'scenario_window_table': 'output.window',
    'topology_binary': 'is not UTF-8 text',
    'topology_bogies_a_number': 'carbody.bogies',
    'topology_carbody_reference': 'wheelsets[1].carbody',
    'topology_damping_nan': 'wheelsets[0].primary.damping',
    'topology_front_negative': 'vehicle.front',
    'topology_inertia_missing': 'carbody.pitch_inertia',
    'topology_length_zero': 'vehicle.length',
    'topology_mass_inf': 'carbody.mass',
    'topology_mass_text': 'carbody.mass',
    'topology_mass_tiny': 'carbody.mass',
    'topology_mass_zero': 'carbody.mass',
    'topology_name_code': 'vehicle.name',
    'topology_name_missing': 'vehicle.name',
    'topology_name_path': 'vehicle.name',
    'topology_offset_huge': 'wheelsets[0]: stands',
    'topology_same_offsets': 'wheelsets[1]: stands at the same position',
    'topology_stiffness_negative': 'wheelsets[0].primary.stiffness',
    'topology_too_many_wheelsets': 'wheelsets: has 102 entries',
    'topology_too_many_wheelsets_in_all': 'bogies: the vehicle has 68 wheelsets',
    'topology_unknown_key': 'carbody.colour',
}


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VTSGEN_CACHE", str(tmp_path / "cache"))


def test_the_corpus_is_there():
    assert sum(p.name.startswith("scenario_") for p in FILES) >= 40
    assert sum(p.name.startswith("topology_") for p in FILES) >= 15
    assert sorted(KEYS) == [p.stem for p in FILES]  # every file says what its message must name


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_hostile_file_exits_2_cleanly(path, tmp_path, capsys):
    out = tmp_path / "out"
    if path.name.startswith("scenario_"):
        commands = [["simulate", str(path), "--out", str(out / "r.nc"), "--summary", str(out / "s.json"), "--quiet"]]
    else:
        commands = [["derive", str(path)], ["generate", str(path), "--out", str(out)]]
    for command in commands:
        code = main(command)  # an uncaught exception fails the test with its traceback
        err = capsys.readouterr().err
        assert code == 2, (command, err)
        assert str(path) in err and "Fix:" in err, err
        assert f"{path}: {KEYS[path.stem]}" in err, err  # refused for the right reason: its key comes first
        assert not out.exists()


def test_an_input_file_too_large_is_refused(tmp_path, capsys):
    path = tmp_path / "huge.toml"
    path.write_bytes(b"# " + b"x" * (17 * 2**20) + b"\n")
    assert main(["simulate", str(path), "--quiet"]) == 2
    assert "larger than a scenario file can be" in capsys.readouterr().err
