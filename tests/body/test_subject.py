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


@pytest.mark.parametrize("text, message", [
    ("shoulder_width: 0.36\ntorso_length: 0.48\n",
     r"key 'shoulder_width' is 0.36 mm, not a person's \(between 150 and 600 mm\): it looks like metres "
     r"\(subject.yaml is in mm: 0.36 metres = 360 mm\)"),
    ("upper_arm_length: 30\n", r"key 'upper_arm_length' is 30 mm.*it looks like centimetres .*= 300 mm"),
    ("upper_arm_length: 10000\n", r"key 'upper_arm_length' is 10000 mm, not a person's.*a typing mistake, or another "
                                  r"unit\?"),
    ("hem_width_ratio: 82\n", r"key 'hem_width_ratio' is 82, but this ratio lies between 0.3 and 1.5 for a person: "
                              r"it looks like a percentage \(write 0.82\)"),
    ("face_drop_ratio: 30\n", r"key 'face_drop_ratio' is 30, .*percentage \(write 0.3\)"),
])
def test_measurements_out_of_human_range_say_the_likely_unit(tmp_path, text, message):
    path = tmp_path / "subject.yaml"
    path.write_text(text)
    with pytest.raises(SubjectError, match=rf"subject.yaml: {message}"):
        load_subject(path)


def test_every_default_and_its_child_and_giant_scalings_are_in_human_range(tmp_path):
    for factor in (0.55, 1.0, 1.3):
        s = SubjectMeasurements().scaled(factor)
        save_subject(s, tmp_path / "subject.yaml")
        assert load_subject(tmp_path / "subject.yaml") == s


def test_ratio_messages_do_not_say_mm(tmp_path):
    path = tmp_path / "subject.yaml"
    path.write_text("face_radius_ratio: -1\n")
    with pytest.raises(SubjectError) as err:
        load_subject(path)
    assert "must be a positive finite ratio" in str(err.value) and "mm" not in str(err.value)
    with pytest.raises(SubjectError) as err:
        SubjectMeasurements(face_drop_ratio=0.0)
    assert "(a ratio)" in str(err.value) and "mm" not in str(err.value)
    with pytest.raises(SubjectError, match=r"'torso_length' must be a positive finite number of mm"):
        SubjectMeasurements(torso_length=float("inf"))


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe\x00binary junk\x80", "not a text file"),
    (b"shoulder_width: [1, 2\n", "not valid YAML"),
    (b"[" * 2000, "not valid YAML"),
])
def test_unreadable_files_are_one_subject_error(tmp_path, content, message):
    path = tmp_path / "subject.yaml"
    path.write_bytes(content)
    with pytest.raises(SubjectError, match=rf"^{tmp_path}/subject.yaml: {message}"):
        load_subject(path)
    with pytest.raises(SubjectError, match=r"is a folder"):
        load_subject(tmp_path)
