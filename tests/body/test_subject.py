import pytest

from torchmocap.body import SubjectError, SubjectMeasurements, load_subject, save_subject


def test_round_trip(tmp_path):
    s = SubjectMeasurements(shoulder_width=390.0, forearm_length=250.0)
    save_subject(s, tmp_path / "subject.yaml")
    assert load_subject(tmp_path / "subject.yaml") == s


def test_missing_keys_default(tmp_path):
    (tmp_path / "subject.yaml").write_text("torso_length: 500\n")
    s = load_subject(tmp_path / "subject.yaml")
    assert s.torso_length == 500.0 and s.shoulder_width == SubjectMeasurements().shoulder_width


@pytest.mark.parametrize("text, key", [
    ("torso_lenght: 500\n", "torso_lenght"),
    ("head_radius: -3\n", "head_radius"),
    ("hand_length: .nan\n", "hand_length"),
    ("upper_arm_length: long\n", "upper_arm_length"),
    ("forearm_radius: 0\n", "forearm_radius"),
])
def test_bad_subject_names_file_and_key(tmp_path, text, key):
    path = tmp_path / "subject.yaml"
    path.write_text(text)
    with pytest.raises(SubjectError) as err:
        load_subject(path)
    assert str(path) in str(err.value) and key in str(err.value)


def test_not_a_mapping(tmp_path):
    path = tmp_path / "subject.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(SubjectError, match="mapping"):
        load_subject(path)


def test_scaling_a_subject_scales_lengths_not_ratios():
    s = SubjectMeasurements(torso_length=500.0, hem_width_ratio=0.8)
    t = s.scaled(1.1)
    assert t.torso_length == pytest.approx(550.0) and t.waist_height == pytest.approx(1.1 * s.waist_height)
    assert t.hem_width_ratio == 0.8
