"""The project's exception hierarchy (one for the whole project).

Bad *input* raises one of these with a specific message. A *run* that goes wrong
(features lost, divergence, joint limits) does not raise: it ends with a named outcome.

    IBVSError
    ├── InvalidInputError (also a ValueError)
    │   ├── NonPositiveDepthError      Z ≤ 0 (true or assumed)
    │   ├── TooFewPointsError          fewer than 3 points
    │   ├── NonFiniteError             NaN / inf in an input
    │   ├── ShapeMismatchError         arrays of mismatched lengths or shapes
    │   ├── DegenerateLayoutError      rank-deficient L̂ (collinear / coincident points)
    │   └── IllConditionedError        an answer double precision cannot give (units, extremes)
    ├── ConfigurationError (also a ValueError)   unknown scenario option, bad parameter
    │   └── IKConvergenceError          inverse kinematics could not reach a pose
    ├── RenderingUnavailableError      no headless OpenGL platform
    └── RecordingError                 a recording sink (file, viewer) failed or timed out
"""

from __future__ import annotations


class IBVSError(Exception):
    """Base class of every exception this project raises on purpose."""


class InvalidInputError(IBVSError, ValueError):
    """An argument is outside the domain of the function."""


class NonPositiveDepthError(InvalidInputError):
    """A depth Z (true or assumed) is ≤ 0: the point is not in front of the camera."""


class TooFewPointsError(InvalidInputError):
    """Fewer than 3 image points: L (2n×6) cannot have rank 6."""


class NonFiniteError(InvalidInputError):
    """An input holds NaN or inf."""


class ShapeMismatchError(InvalidInputError):
    """Arrays that must agree in length or shape do not."""


class DegenerateLayoutError(InvalidInputError):
    """The (estimated) interaction matrix is rank deficient (collinear or coincident points)."""


class IllConditionedError(InvalidInputError):
    """The inputs are valid but the answer cannot be computed reliably in double precision:
    magnitudes in mismatched units (pixels where normalized coordinates are expected, depths
    far from the layout's scale) or ẑ/z ratios too extreme to resolve. Refused, rather than
    answered wrongly; the message names the magnitudes."""


class ConfigurationError(IBVSError, ValueError):
    """An unknown option or an out-of-range parameter of a scenario, runner or model."""


class IKConvergenceError(ConfigurationError):
    """Inverse kinematics did not reach the requested camera pose (unreachable, or stuck at
    joint limits). ``residual`` is (translation m, rotation rad) of the best attempt and
    ``q_best`` its configuration (ordered as the arm joint names)."""

    def __init__(self, message: str, residual: tuple[float, float], q_best) -> None:
        super().__init__(message)
        self.residual = residual
        self.q_best = q_best


class RenderingUnavailableError(IBVSError, RuntimeError):
    """No headless OpenGL platform could be initialised."""


class RecordingError(IBVSError):
    """A sink of a Rerun recording failed or did not answer in time: the .rrd file could not be
    written (a full disk, a file-writer that stopped), no viewer answered at the ``--connect``
    URL, the ``--serve`` viewer server did not start. The message names the sink as the command
    line did (``--connect rerun+http://127.0.0.1:9876/proxy: no viewer answered within 5 s``).
    Raised by the recorder's close after every other sink was closed (the .rrd file first)."""
