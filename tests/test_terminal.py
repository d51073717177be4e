"""Terminal text: warnings cut to one line keep what is wrong before where it was."""

from __future__ import annotations

from vimu.terminal import WIDTH, warning_line


def test_a_long_leading_path_gives_way_to_the_message():
    path = "/tmp/" + "x" * 80 + "/run_a/trajectory.tum"
    line = warning_line(f"{path}: duplicate rows dropped: 3", pointer="(see metrics.json)")
    assert line == "warning: …/run_a/trajectory.tum: duplicate rows dropped: 3"


def test_a_long_message_is_cut_at_a_word_and_points_at_the_file():
    text = "gt.tum: RPE at 10 m skipped: " + "no pose pair 10 m apart " * 6
    line = warning_line(text, pointer="(see metrics.json)")
    assert len(line) <= WIDTH and line.endswith("… (see metrics.json)")
    assert line.startswith("warning: gt.tum: RPE at 10 m skipped: no pose pair")
    assert warning_line(text, wide=True) == f"warning: {' '.join(text.split())}"
