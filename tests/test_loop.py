"""The teleoperation loop: pose-sequence files, the One Euro filter, the frame sources (webcams faked at
cv2.VideoCapture's interface, recordings, the simulated rig) and the loop's safety rules, then the whole loop from
the simulated rig through the shipped policy into the twin."""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest

from theta_sim.actuation.registry import create_hand
from theta_sim.cli import main
from theta_sim.gestures import find_gesture, load_gestures
from theta_sim.joints import JOINT_NAMES
from theta_sim.loop.one_euro import OneEuroConfig, OneEuroFilter
from theta_sim.loop.sequence import (
    HEADER, SequenceError, SequenceRecorder, gesture_sequence, read_sequence,
)
from theta_sim.loop.sources import SimSource, SourceError, Triplet, VideoSource, WebcamSource
from theta_sim.loop.teleop import run_teleop
from theta_sim.twin.cameras import CAMERA_NAMES

GESTURES = load_gestures()


# -- pose sequences ------------------------------------------------------------------------------------------------

def test_a_recorded_sequence_reads_back(tmp_path):
    path = tmp_path / "run.csv"
    with SequenceRecorder(path) as recorder:
        recorder.add(0.0, np.full(15, 180.0))
        recorder.add(0.5, np.full(15, 120.0))
        recorder.add(0.5, np.full(15, 100.0))  # the same tick twice: nudged to keep times increasing
    sequence = read_sequence(path)
    assert sequence.times[0] == 0.0 and sequence.times[1] == 0.5 and sequence.times[2] > 0.5
    np.testing.assert_allclose(sequence.angles[:, 3], [180.0, 120.0, 100.0])
    np.testing.assert_allclose(sequence.at(0.25), np.full(15, 150.0))


@pytest.mark.parametrize("rows, problem", [
    ([["t", *JOINT_NAMES[:-1]]], "header"),
    ([list(HEADER), ["0", *["150"] * 15], ["0", *["150"] * 15]], "row 3: t = 0 does not come after 0"),
    ([list(HEADER), ["0", *["150"] * 14, "200"]], "pinky_dip: 200 deg is outside"),
    ([list(HEADER), ["0", *["150"] * 14, "nan"]], "not a finite number"),
    ([list(HEADER), ["0", *["150"] * 14, "x"]], "'x' is not a number"),
    ([list(HEADER)], "no rows"),
])
def test_a_bad_sequence_file_names_its_problem(tmp_path, rows, problem):
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(",".join(row) for row in rows) + "\n")
    with pytest.raises(SequenceError, match=problem):
        read_sequence(path)


def test_a_gesture_tour_holds_each_gesture():
    fist, palm = find_gesture(GESTURES, "Closed Fist"), find_gesture(GESTURES, "Open Palm")
    tour = gesture_sequence([palm, fist], hold_s=1.0, move_s=0.5)
    np.testing.assert_allclose(tour.at(0.5), palm.angles)
    np.testing.assert_allclose(tour.at(2.0), np.clip(fist.angles, 90, 180))
    assert tour.duration == pytest.approx(2.5)


# -- One Euro ------------------------------------------------------------------------------------------------------

def test_one_euro_steadies_a_still_joint_and_follows_a_move():
    rng = np.random.default_rng(0)
    still = OneEuroFilter(OneEuroConfig(min_cutoff_hz=1.0, beta=0.05))
    out = [still(k / 30, 150.0 + rng.normal(0, 2.0, 15)) for k in range(300)]
    assert np.std(np.array(out[100:])) < 0.5 * 2.0  # jitter at rest shrinks
    moving = OneEuroFilter(OneEuroConfig(min_cutoff_hz=1.0, beta=0.05))
    ramp = [moving(k / 30, np.full(15, 100.0 + 60.0 * k / 30)) for k in range(60)]  # 60 deg/s
    assert abs(ramp[-1][0] - (100.0 + 60.0 * 59 / 30)) < 5.0  # fast moves are not lagged much


def test_one_euro_rejects_nonsense_settings():
    with pytest.raises(ValueError, match="min_cutoff_hz"):
        OneEuroConfig(min_cutoff_hz=0.0)
    with pytest.raises(ValueError, match="beta"):
        OneEuroConfig(beta=float("nan"))


# -- webcams, faked at cv2.VideoCapture's interface ----------------------------------------------------------------

class FakeCamera:
    """cv2.VideoCapture's interface: a solid BGR colour per camera at ``fps``, its frames ``phase_s`` behind the
    others' (webcams are not synchronised); dies after ``dies_after`` frames."""

    def __init__(self, bgr: tuple[int, int, int], *, fps: float = 60.0, phase_s: float = 0.0,
                 dies_after: int | None = None, opens: bool = True) -> None:
        self.bgr, self.period, self.phase_s, self.dies_after, self.opens = bgr, 1 / fps, phase_s, dies_after, opens
        self.frames, self.released = 0, False
        self._next: float | None = None

    def isOpened(self) -> bool:  # noqa: N802
        return self.opens

    def set(self, prop, value) -> bool:
        return True

    def read(self):
        if self._next is None:
            self._next = time.monotonic() + self.phase_s
        self._next += self.period
        time.sleep(max(0.0, self._next - time.monotonic()))
        if self.dies_after is not None and self.frames >= self.dies_after:
            return False, None
        self.frames += 1
        return True, np.full((48, 64, 3), self.bgr, np.uint8)

    def release(self) -> None:
        self.released = True


COLOURS = {"front": (255, 0, 0), "left": (0, 255, 0), "right": (0, 0, 255)}  # BGR


def _cameras(**overrides):
    cameras = {name: FakeCamera(COLOURS[name], **overrides.get(name, {})) for name in CAMERA_NAMES}
    return cameras, lambda device: cameras[device]


def test_webcam_triplets_come_in_camera_order_as_rgb():
    cameras, factory = _cameras()
    with WebcamSource(list(CAMERA_NAMES), capture_factory=factory) as source:
        triplets = [source.read() for _ in range(5)]
    for triplet in triplets:
        assert list(triplet.views) == list(CAMERA_NAMES)
        for name, image in triplet.views.items():
            assert tuple(image[0, 0]) == COLOURS[name][::-1]  # BGR at the source, RGB after
    assert [t.index for t in triplets] == list(range(5))
    assert all(camera.released for camera in cameras.values())


def test_a_camera_that_will_not_open_is_named():
    _, factory = _cameras(left={"opens": False})
    with pytest.raises(SourceError, match="camera left"):
        with WebcamSource(list(CAMERA_NAMES), capture_factory=factory):
            pass


def test_a_camera_that_dies_mid_run_is_named():
    _, factory = _cameras(right={"dies_after": 5})
    with WebcamSource(list(CAMERA_NAMES), capture_factory=factory) as source:
        with pytest.raises(SourceError, match="camera right .* stopped delivering"):
            for _ in range(50):
                source.read()


def test_a_camera_out_of_step_gives_no_triplets_and_the_skew_is_measured():
    in_step = {name: {"fps": 10.0} for name in CAMERA_NAMES}
    _, factory = _cameras(**in_step)
    with WebcamSource(list(CAMERA_NAMES), capture_factory=factory, max_skew_s=0.04) as source:
        triplets = [source.read() for _ in range(4)]
    assert all(t.skew_s <= 0.04 for t in triplets) and source.skipped == 0
    lagging = {**in_step, "left": {"fps": 10.0, "phase_s": 0.05}}  # 50 ms behind the other two
    _, factory = _cameras(**lagging)
    with WebcamSource(list(CAMERA_NAMES), capture_factory=factory, max_skew_s=0.04, stall_s=0.6) as source:
        with pytest.raises(SourceError, match="out of step"):
            for _ in range(20):
                source.read()
        assert source.skipped >= 2 and min(source.skews_s) > 0.04


def test_the_webcam_source_needs_three_cameras():
    with pytest.raises(SourceError, match="needs 3 cameras"):
        WebcamSource([0, 1])


# -- recordings ----------------------------------------------------------------------------------------------------

def test_recorded_folders_play_in_lockstep_and_end_with_the_shortest(tmp_path):
    folders = []
    for name, count in zip(CAMERA_NAMES, (4, 3, 5)):
        folder = tmp_path / name
        folder.mkdir()
        for k in range(count):
            cv2.imwrite(str(folder / f"{k:04d}.png"), np.full((24, 32, 3), COLOURS[name], np.uint8))
        folders.append(folder)
    with VideoSource(folders, fps=10) as source:
        triplets = []
        while (triplet := source.read()) is not None:
            triplets.append(triplet)
    assert len(triplets) == 3
    assert tuple(triplets[0].views["right"][0, 0]) == COLOURS["right"][::-1]
    assert triplets[2].time == pytest.approx(0.2)


def test_a_missing_or_empty_recording_is_named(tmp_path):
    front = tmp_path / "front"
    front.mkdir()
    cv2.imwrite(str(front / "0000.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(SourceError, match="camera left not found"):
        with VideoSource([front, tmp_path / "nope", front]):
            pass
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SourceError, match="camera right cannot be read"):
        with VideoSource([front, front, empty]):
            pass


# -- the loop's safety rules, with a recording hand ----------------------------------------------------------------

class ScriptedSource:
    """Triplets of black frames; raises ``fail_with`` at triplet ``fail_at``."""

    fps, skipped = 30.0, 0

    def __init__(self, count: int, fail_at: int | None = None, fail_with: BaseException | None = None) -> None:
        self.count, self.fail_at, self.fail_with, self.served = count, fail_at, fail_with, 0

    def read(self):
        if self.served == self.fail_at:
            raise self.fail_with
        if self.served >= self.count:
            return None
        self.served += 1
        views = {name: np.zeros((8, 8, 3), np.uint8) for name in CAMERA_NAMES}
        return Triplet(views, dict.fromkeys(CAMERA_NAMES, self.served / 30), truth=np.full(15, 150.0))


def test_a_prediction_that_is_not_finite_never_reaches_the_hand(recording_hand):
    outputs = iter([np.full(15, 150.0), np.full(15, np.nan), np.full(15, np.inf), np.full(14, 150.0),
                    np.full(15, 140.0)])
    summary = run_teleop(ScriptedSource(5), lambda views: next(outputs), recording_hand, smoothing=None)
    assert (summary.frames, summary.rejected) == (2, 3)
    assert len(recording_hand.written) == 2 and all(np.all(np.isfinite(w)) for w in recording_hand.written)


@pytest.mark.parametrize("failure, stopped_by", [(SourceError("camera left stopped delivering frames"), "source"),
                                                 (KeyboardInterrupt(), "Ctrl-C")])
def test_a_failure_or_ctrl_c_leaves_the_hand_safe_and_the_recording_complete(recording_hand, tmp_path, failure,
                                                                             stopped_by):
    recorder = SequenceRecorder(tmp_path / "run.csv")
    summary = run_teleop(ScriptedSource(10, fail_at=4, fail_with=failure), lambda views: np.full(15, 120.0),
                         recording_hand, record=recorder)
    assert stopped_by in summary.stopped_by and summary.frames == 4
    slack = [c.max_deg if c.inverted else c.min_deg for c in recording_hand.calibration.ordered()]
    np.testing.assert_allclose(recording_hand.written[-1], slack)  # the safe pose, last
    assert len(read_sequence(tmp_path / "run.csv").times) == 4


# -- the whole loop ------------------------------------------------------------------------------------------------

LOOP_MAE_BOUND_DEG = 8.0  # the shipped policy measured 4.1-5.2 deg on gesture tours of the nominal scene


def test_sim_source_through_the_shipped_policy_drives_the_twin():
    from theta_sim.perception.policy import Policy

    policy = Policy()
    tour = gesture_sequence([find_gesture(GESTURES, name) for name in ("Open Palm", "Closed Fist", "Number Two")],
                            hold_s=0.6, move_s=0.3)
    with SimSource(tour, fps=10) as source, create_hand("sim") as hand:
        summary = run_teleop(source, lambda views: policy.predict(views).angles, hand)
    assert summary.frames == source.frames and summary.rejected == 0
    print(summary.report())
    assert summary.mae_deg < LOOP_MAE_BOUND_DEG
    assert summary.reached_mae_deg < LOOP_MAE_BOUND_DEG + 4.0  # the twin's PIP/DIP coupling adds its own error


def test_a_randomised_session_renders_another_scene_the_same_way_each_time():
    tour = gesture_sequence([find_gesture(GESTURES, "Open Palm")], hold_s=0.2, move_s=0.1)

    def first_front(seed):
        with SimSource(tour, size=(160, 120), fps=10, randomize_seed=seed) as source:
            return source.read().views["front"]

    nominal, drawn = first_front(None), first_front(3)
    assert nominal.shape == drawn.shape == (120, 160, 3)
    assert np.abs(nominal.astype(int) - drawn).mean() > 5  # lights, background, noise: another picture
    np.testing.assert_array_equal(drawn, first_front(3))  # the same seed, the same session


def test_teleop_command_prints_its_latencies(capsys, tmp_path):
    assert main(["teleop", "--frames", "4", "--fps", "10", "--json", "--record", str(tmp_path / "run.csv")]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["frames"] == 4 and report["stopped_by"] == "the frame limit (4)"
    assert set(report["stage_ms"]) == {"capture", "perception", "smoothing", "send"}
    assert report["stage_ms"]["perception"] > 0 and report["loop_hz"] > 0
    assert len(read_sequence(tmp_path / "run.csv").times) == 4


def test_teleop_names_a_missing_source_option(capsys):
    assert main(["teleop", "--source", "webcam"]) != 0
    assert "--cameras" in capsys.readouterr().err




# -- replay --------------------------------------------------------------------------------------------------------

def test_replay_renders_the_twin_to_an_mp4(tmp_path, capsys):
    path = tmp_path / "run.csv"
    with SequenceRecorder(path) as recorder:
        recorder.add(0.0, np.full(15, 180.0))
        recorder.add(0.5, np.full(15, 120.0))
    video = tmp_path / "replay.mp4"
    assert main(["replay", "--angles", str(path), "--fps", "10", "--video", str(video), "--size", "160x120"]) == 0
    assert "replayed 6 commands over 0.50 s on sim" in capsys.readouterr().out
    capture, frames = cv2.VideoCapture(str(video)), 0
    while capture.read()[0]:
        frames += 1
    assert frames == 6
    both = tmp_path / "both.mp4"
    assert main(["replay", "--angles", str(path), "--fps", "10", "--video", str(both), "--size", "160x120",
                 "--operator"]) == 0
    capture = cv2.VideoCapture(str(both))
    ok, first = capture.read()
    ok_twin, twin_only = cv2.VideoCapture(str(video)).read()
    assert ok and ok_twin and first.shape[0] > 1.8 * twin_only.shape[0]  # the operator's views above the twin's


def test_replay_to_video_needs_the_twin(tmp_path, capsys):
    path = tmp_path / "run.csv"
    with SequenceRecorder(path) as recorder:
        recorder.add(0.0, np.full(15, 180.0))
    with FakeFirmwareForReplay() as port:
        assert main(["replay", "--angles", str(path), "--backend", "serial", "--port", port,
                     "--video", str(tmp_path / "x.mp4")]) != 0
    assert "needs the simulated hand" in capsys.readouterr().err


class FakeFirmwareForReplay:
    def __enter__(self) -> str:
        from serial_fakes import FakeFirmware

        self.firmware = FakeFirmware()
        self.firmware.start()
        return self.firmware.port

    def __exit__(self, *exc_info) -> None:
        self.firmware.stop()


# -- capturing a real dataset --------------------------------------------------------------------------------------

def test_capture_writes_a_dataset_that_check_accepts_and_resumes(tmp_path):
    from theta_sim.dataset.check import check_dataset
    from theta_sim.dataset.labels import load_labels
    from theta_sim.gestures import GESTURE_CSV
    from theta_sim.loop.capture import capture_dataset

    gestures = [find_gesture(GESTURES, "Open Palm"), find_gesture(GESTURES, "Closed Fist")]
    table = GESTURE_CSV.read_text()
    out, named = tmp_path / "real", []
    _, factory = _cameras(right={"dies_after": 3})  # the first run stops when a camera dies, mid-gesture
    with WebcamSource(list(CAMERA_NAMES), capture_factory=factory) as source:
        with pytest.raises(SourceError, match="camera right"):
            capture_dataset(source, gestures, 2, out, table, ready=lambda g, left: named.append((g.name, left)),
                            say=lambda line: None)
    assert load_labels(out).records and check_dataset(out) == []  # what was taken is a valid dataset already
    first = len(load_labels(out).records)
    _, factory = _cameras()
    with WebcamSource(list(CAMERA_NAMES), capture_factory=factory) as source:
        report = capture_dataset(source, gestures, 2, out, table, ready=lambda g, left: named.append((g.name, left)),
                                 say=lambda line: None)
    records = load_labels(out).records
    assert report.total == len(records) == 4 and report.captured == 4 - first
    assert check_dataset(out) == []
    assert [r.gesture_name for r in records] == ["Open Palm", "Open Palm", "Closed Fist", "Closed Fist"]
    np.testing.assert_allclose(records[2].angles, find_gesture(GESTURES, "Closed Fist").angles)
    assert len({r.sample_id for r in records}) == 4  # resuming took up the numbering, no sample twice
    assert named[0] == ("Open Palm", 2)


# -- the demo ------------------------------------------------------------------------------------------------------

def test_demo_writes_the_video_the_plot_and_the_report(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--frames", "6", "--quiet"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == 6 and report["loop_hz"] > 0
    assert set(report["mae_deg"]) == {"predicted_vs_performed", "reached_vs_performed", "reached_vs_reachable_target"}
    assert set(report["per_joint_mae_deg"]["predicted_vs_performed"]) == set(JOINT_NAMES)
    capture, frames = cv2.VideoCapture(str(out / "demo.mp4")), 0
    while capture.read()[0]:
        frames += 1
    assert frames == 6
    plot = cv2.imread(str(out / "angles.png"))
    assert plot is not None and plot.shape[0] > 300
    assert "wrote" in capsys.readouterr().out
