# Type stubs of the `guvsort` extension module (python/src/lib.rs); maturin puts
# them in the wheel with a py.typed marker.
from os import PathLike
from typing import Any, Literal, Optional, Union

import numpy.typing as npt

__version__: str

#: The keyword options of analyze(): `guvsort analyze`'s flags with underscores.
ANALYZE_OPTIONS: tuple[str, ...]

class GuvsortError(Exception):
    """Base of guvsort's errors; the message starts with the file."""

    file: str
    #: The dataset, attribute or column at fault, or None.
    field: Optional[str]
    #: What `guvsort analyze` exits with on the same input (1, 3 or 4).
    exit_code: int

class ReadError(GuvsortError):
    """The file cannot be read (missing, not HDF5, truncated, no contours, bad table)."""

class MetadataError(GuvsortError):
    """A metadata item is missing or invalid; `field` is the file attribute."""

    #: The keyword of analyze() that gives the item (e.g. "temperature").
    option: Optional[str]

class NoEventsError(GuvsortError):
    """No event passed the filters."""

    #: The partial analysis: the dict without populations and mixture, with
    #: "per_event" when analyze() was called with per_event=True.
    analysis: dict[str, Any]

def analyze(
    path: Union[str, "PathLike[str]"],
    *,
    per_event: bool = False,
    components: Union[int, Literal["auto"], None] = None,
    seed: Optional[int] = None,
    mixture: Optional[Literal["deconvolved", "plain"]] = None,
    pixel_size: Optional[float] = None,
    flow_rate: Optional[float] = None,
    channel_width: Optional[float] = None,
    medium: Optional[str] = None,
    temperature: Optional[float] = None,
    viscosity: Optional[float] = None,
    max_area_ratio: Optional[float] = None,
    area_min: Optional[float] = None,
    area_max: Optional[float] = None,
    max_deform: Optional[float] = None,
    d_floor: Optional[float] = None,
    no_pixelation_correction: bool = False,
) -> dict[str, Any]:
    """The batch method of `guvsort analyze` on one file: the dict of its `--json`.

    None (the default of every option) means "not given": the file's metadata, the
    command's default. per_event=True adds "per_event": a dict of numpy arrays.
    """

def features(
    contour: npt.ArrayLike, pixel_size: float
) -> dict[str, float]:
    """Shape-In features of one (N, 2) contour of whole pixel coordinates (x, y)."""
