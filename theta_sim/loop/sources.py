"""Frame sources: each yields triplets of RGB frames in CAMERA_NAMES order with their timestamps.

- ``WebcamSource``: three OpenCV cameras, each read on its own thread; a triplet is the newest frame of each, and
  one whose frames were taken further apart than ``max_skew_s`` is not used.
- ``VideoSource``: three video files or image folders played in lockstep (recorded runs).
- ``SimSource``: the operator hand performs a pose sequence in the simulated rig and the three cameras render it.

BGR (OpenCV's order) becomes RGB once, here at the source. A camera that fails to open or stops delivering raises
``SourceError`` naming it.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from theta_sim.errors import ThetaSimError
from theta_sim.loop.sequence import PoseSequence
from theta_sim.twin.cameras import CAMERA_NAMES

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


class SourceError(ThetaSimError):
    """A camera or recording that cannot deliver frames; the message names it."""


@dataclass(frozen=True)
class Triplet:
    views: dict[str, np.ndarray]  # RGB uint8 H x W x 3, CAMERA_NAMES order
    stamps: dict[str, float]  # when each frame was taken, seconds on the source's clock
    truth: np.ndarray | None = None  # the 15 angles shown, where the source knows them (sim)
    index: int = 0  # the triplet's number from the source's start (frames skipped leave gaps)

    @property
    def skew_s(self) -> float:
        return max(self.stamps.values()) - min(self.stamps.values())

    @property
    def time(self) -> float:
        return max(self.stamps.values())


class FrameSource(ABC):
    """Use as a context manager; ``read()`` returns the next triplet, or None when a recording has ended."""

    fps: float = 30.0  # the rate frames are taken at
    skipped: int = 0  # triplets not delivered because the loop was slower than the source (or too skewed)

    def open(self) -> None:  # noqa: B027  (sources with nothing to open keep the default)
        pass

    def close(self) -> None:  # noqa: B027
        pass

    @abstractmethod
    def read(self) -> Triplet | None: ...

    def __enter__(self) -> FrameSource:
        self.open()
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


# -- webcams ------------------------------------------------------------------------------------------------------

@dataclass
class _Grabber:
    """One camera on its own thread, keeping only its newest frame."""

    name: str
    capture: object
    frame: np.ndarray | None = None
    stamp: float = 0.0
    serial: int = 0  # frames delivered so far
    failed: str | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        import cv2

        while not self.stop.is_set():
            ok, bgr = self.capture.read()
            stamp = time.monotonic()
            if not ok or bgr is None:
                self.failed = "stopped delivering frames"
                return
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            with self.lock:
                self.frame, self.stamp, self.serial = rgb, stamp, self.serial + 1


class WebcamSource(FrameSource):
    """Three cameras (indices or device paths) in CAMERA_NAMES order, 640x480 at 30 fps by default."""

    def __init__(self, devices: Sequence[int | str], *, size: tuple[int, int] = (640, 480), fps: float = 30.0,
                 max_skew_s: float = 0.040, stall_s: float = 1.0,
                 capture_factory: Callable[[int | str], object] | None = None) -> None:
        if len(devices) != len(CAMERA_NAMES):
            raise SourceError(f"the webcam source needs {len(CAMERA_NAMES)} cameras ({', '.join(CAMERA_NAMES)}), "
                              f"got {len(devices)}")
        self.devices, self.size, self.fps = list(devices), size, fps
        self.max_skew_s, self.stall_s = max_skew_s, stall_s
        self._factory = capture_factory
        self._grabbers: list[_Grabber] = []
        self._threads: list[threading.Thread] = []
        self._last_serials: tuple[int, ...] | None = None
        self._index = 0
        self.skews_s: list[float] = []  # of every triplet considered, used or not

    def open(self) -> None:
        import cv2

        factory = self._factory or cv2.VideoCapture
        for name, device in zip(CAMERA_NAMES, self.devices):
            capture = factory(device)
            if not capture.isOpened():
                self.close()
                raise SourceError(f"camera {name} ({device!r}) cannot be opened")
            capture.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            capture.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
            capture.set(cv2.CAP_PROP_FPS, self.fps)
            self._grabbers.append(_Grabber(name, capture))
        for grabber in self._grabbers:
            thread = threading.Thread(target=grabber.run, name=f"camera-{grabber.name}", daemon=True)
            thread.start()
            self._threads.append(thread)

    def close(self) -> None:
        for grabber in self._grabbers:
            grabber.stop.set()
        for thread in self._threads:
            thread.join(timeout=1.0)
        for grabber in self._grabbers:
            grabber.capture.release()
        self._grabbers, self._threads = [], []

    def read(self) -> Triplet | None:
        """The newest frame of each camera, once every camera has a frame newer than the last triplet's."""
        deadline = time.monotonic() + self.stall_s
        last_skew_s = None  # of a triplet skipped while waiting here
        while True:
            for grabber in self._grabbers:
                if grabber.failed:
                    raise SourceError(f"camera {grabber.name} ({self.devices[CAMERA_NAMES.index(grabber.name)]!r}) "
                                      f"{grabber.failed}")
            snapshot = []
            for grabber in self._grabbers:
                with grabber.lock:
                    snapshot.append((grabber.frame, grabber.stamp, grabber.serial))
            serials = tuple(s for _, _, s in snapshot)
            fresh = all(frame is not None for frame, _, _ in snapshot) and (
                self._last_serials is None or all(a > b for a, b in zip(serials, self._last_serials)))
            if fresh:
                self._last_serials = serials
                stamps = {name: stamp for name, (_, stamp, _) in zip(CAMERA_NAMES, snapshot)}
                triplet = Triplet({name: frame for name, (frame, _, _) in zip(CAMERA_NAMES, snapshot)}, stamps,
                                  index=self._index)
                self._index += 1
                self.skews_s.append(triplet.skew_s)
                if triplet.skew_s <= self.max_skew_s:
                    return triplet
                self.skipped += 1  # taken too far apart to be one moment: never fed to the policy
                last_skew_s = triplet.skew_s
            if time.monotonic() > deadline:
                if last_skew_s is not None:
                    raise SourceError(f"no triplet taken within {self.max_skew_s * 1000:.0f} ms for "
                                      f"{self.stall_s:g} s (the last was {last_skew_s * 1000:.0f} ms apart): "
                                      f"a camera is out of step")
                late = [g.name for g, s, last in zip(self._grabbers, serials, self._last_serials or serials)
                        if self._last_serials is None or s <= last]
                raise SourceError(f"camera(s) {', '.join(late)} delivered no new frame for {self.stall_s:g} s")
            time.sleep(0.001)


# -- recordings ----------------------------------------------------------------------------------------------------

class _FolderReader:
    def __init__(self, folder: Path) -> None:
        self.files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        self.position = 0

    def isOpened(self) -> bool:  # noqa: N802  (cv2.VideoCapture's name)
        return bool(self.files)

    def read(self):
        import cv2

        if self.position >= len(self.files):
            return False, None
        image = cv2.imread(str(self.files[self.position]), cv2.IMREAD_COLOR)
        self.position += 1
        return image is not None, image

    def release(self) -> None:
        pass


class VideoSource(FrameSource):
    """Three video files or image folders (CAMERA_NAMES order) played in lockstep at ``fps``; ends with the
    shortest."""

    def __init__(self, paths: Sequence[str | Path], fps: float = 30.0) -> None:
        if len(paths) != len(CAMERA_NAMES):
            raise SourceError(f"the video source needs {len(CAMERA_NAMES)} recordings ({', '.join(CAMERA_NAMES)}), "
                              f"got {len(paths)}")
        self.paths, self.fps = [Path(p) for p in paths], fps
        self._readers: list = []
        self._index = 0

    def open(self) -> None:
        import cv2

        for name, path in zip(CAMERA_NAMES, self.paths):
            if not path.exists():
                self.close()
                raise SourceError(f"recording for camera {name} not found: {path}")
            reader = _FolderReader(path) if path.is_dir() else cv2.VideoCapture(str(path))
            if not reader.isOpened():
                self.close()
                raise SourceError(f"recording for camera {name} cannot be read: {path}")
            self._readers.append(reader)

    def close(self) -> None:
        for reader in self._readers:
            reader.release()
        self._readers = []

    def read(self) -> Triplet | None:
        import cv2

        views = {}
        for name, reader in zip(CAMERA_NAMES, self._readers):
            ok, bgr = reader.read()
            if not ok:
                return None  # the shortest recording has ended
            views[name] = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        t = self._index / self.fps
        triplet = Triplet(views, dict.fromkeys(CAMERA_NAMES, t), index=self._index)
        self._index += 1
        return triplet


# -- the simulated rig ---------------------------------------------------------------------------------------------

class SimSource(FrameSource):
    """The operator hand performing ``sequence`` at ``fps``, rendered by the rig's three cameras.

    ``randomize_seed``: the scene of one session drawn as the renderer randomises a dataset sample (lights, skin,
    background, camera jitter, exposure, noise), held for the whole run; None (the default) renders the nominal
    scene. ``realtime``: the sequence runs on the wall clock, and frames the loop is too slow for are skipped, as a
    camera's would be; otherwise every frame is delivered in turn (repeatable, for tests and video)."""

    def __init__(self, sequence: PoseSequence, *, size: tuple[int, int] = (320, 240), fps: float = 30.0,
                 side: str = "right", realtime: bool = False, randomize_seed: int | None = None) -> None:
        self.sequence, self.size, self.fps, self.side, self.realtime = sequence, size, fps, side, realtime
        self.randomize_seed = randomize_seed
        self.frames = int(sequence.duration * fps) + 1
        self._operator = None
        self._capture = None
        self._scene = None  # (appearance, randomizer, backgrounds) when randomised
        self._index = 0
        self._started: float | None = None
        self.render_s: list[float] = []  # the source's own rendering time per frame (not the loop's)

    def open(self) -> None:
        from theta_sim.dataset.poses import appearance_rng
        from theta_sim.dataset.subjects import HAND_MATERIALS
        from theta_sim.operator.hand import OperatorHand
        from theta_sim.render.capture import MaskedThreeViewCapture
        from theta_sim.render.randomization import (
            BackgroundSource, RandomizationConfig, SceneRandomizer, sample_appearance,
        )

        self._operator = OperatorHand(self.side)
        if self.randomize_seed is None:  # no background to put behind the hand: no masks needed
            from theta_sim.render.views import ThreeViewRenderer

            self._capture = ThreeViewRenderer(self._operator.model, *self.size)
            return
        self._capture = MaskedThreeViewCapture(self._operator.model, *self.size)
        config = RandomizationConfig.for_hand("operator")
        appearance = sample_appearance(config, appearance_rng(self.randomize_seed, 0))
        randomizer = SceneRandomizer(self._operator.model, HAND_MATERIALS["operator"])
        randomizer.apply(appearance, self._operator.data)
        self._scene = (appearance, randomizer, BackgroundSource(config))

    def close(self) -> None:
        if self._scene is not None:
            self._scene[1].restore(self._operator.data)
        if self._capture is not None:
            self._capture.close()
        self._capture = self._operator = self._scene = None

    def read(self) -> Triplet | None:
        from theta_sim.operator.hand import OperatorPose
        from theta_sim.render.randomization import finish_image

        if self.realtime:
            now = time.monotonic()
            if self._started is None:
                self._started = now
            due = int((now - self._started) * self.fps)
            if due > self._index:
                self.skipped += due - self._index
                self._index = due
        if self._index >= self.frames:
            return None
        t = self.sequence.times[0] + self._index / self.fps
        angles = self.sequence.at(t)
        began = time.perf_counter()
        self._operator.pose(OperatorPose(tuple(float(a) for a in angles)))
        if self._scene is None:
            views = self._capture.render(self._operator.data)
        else:
            captured = self._capture.capture(self._operator.data)
            appearance, _, backgrounds = self._scene
            views = {name: finish_image(rgb, mask, appearance, k, backgrounds)
                     for k, (name, (rgb, mask)) in enumerate(captured.items())}
        self.render_s.append(time.perf_counter() - began)
        triplet = Triplet(views, dict.fromkeys(CAMERA_NAMES, t), truth=angles, index=self._index)
        self._index += 1
        return triplet
