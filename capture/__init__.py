"""What real cameras produce: the stereo rig, the take format, devices and calibration.

Depends on nothing else of the project (OpenCV and NumPy only): ``synth`` renders *into*
these formats and the application reads from them, so a user's real recordings never
need the renderer.

Modules: :mod:`capture.rig` (the calibrated pair and its YAML), :mod:`capture.take` (the
recording format and its ground truth), :mod:`capture.devices` (live cameras: threaded
capture with arrival times), :mod:`capture.boards` and :mod:`capture.calibrate` (stereo
calibration from chessboards), :mod:`capture.rigcheck` (a take's epipolar health check),
:mod:`capture.markers` (marker recordings: Qualisys TSV, C3D, TRC, STB keypoints),
:mod:`capture.calibfiles` (other systems' calibration files into the rig).
"""

from capture.boards import (
    BoardSpec,
    StereoImages,
    detect_board,
    detect_pair,
    iter_pairs,
    orient_like,
)
from capture.calibfiles import read_calibration, read_dat_calibration, read_stb_camera_params
from capture.calibrate import Calibration, CalibrationOptions, calibrate_stereo, write_report
from capture.devices import StereoCamera, StereoCapture, StereoFrame
from capture.errors import CalibrationError, CameraError, CaptureError, RigError, TakeError
from capture.markers import (
    STB_KEYPOINTS,
    MarkerFileError,
    MarkerRecording,
    read_markers,
    write_markers,
)
from capture.rig import StereoRig, load_rig, save_rig
from capture.rigcheck import (
    DelayEstimate,
    RigCheck,
    check_rig,
    epipolar_matches,
    estimate_right_delay,
)
from capture.take import (
    LAYOUTS,
    ROOT_COORDS,
    Take,
    TakeWriter,
    Truth,
    load_truth,
    read_take,
    save_truth,
    write_take,
)

__all__ = [
    "LAYOUTS",
    "ROOT_COORDS",
    "STB_KEYPOINTS",
    "BoardSpec",
    "Calibration",
    "CalibrationError",
    "CalibrationOptions",
    "CameraError",
    "CaptureError",
    "DelayEstimate",
    "MarkerFileError",
    "MarkerRecording",
    "RigCheck",
    "RigError",
    "StereoCamera",
    "StereoCapture",
    "StereoFrame",
    "StereoImages",
    "StereoRig",
    "Take",
    "TakeError",
    "TakeWriter",
    "Truth",
    "calibrate_stereo",
    "check_rig",
    "detect_board",
    "detect_pair",
    "epipolar_matches",
    "estimate_right_delay",
    "iter_pairs",
    "load_rig",
    "load_truth",
    "orient_like",
    "read_calibration",
    "read_dat_calibration",
    "read_markers",
    "read_stb_camera_params",
    "read_take",
    "save_rig",
    "save_truth",
    "write_markers",
    "write_report",
    "write_take",
]
