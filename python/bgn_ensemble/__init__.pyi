"""Type stubs of bgn_ensemble (docstrings: bgn_ensemble/__init__.py, docs/python.md)."""

from os import PathLike
from typing import Any, Callable, Dict, Literal, Mapping, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Backend = Literal["cpu", "gpu", "reference"]
Precision = Literal["f64", "f32"]
Progress = Callable[[int, int, int, int, float], Any]

class Result:
    summary: Dict[str, np.ndarray]
    timeseries: Dict[str, np.ndarray]
    final_polygons: Dict[str, np.ndarray]
    snapshots: Dict[str, np.ndarray]
    manifest: Dict[str, Any]
    out: Optional[Union[str, PathLike[str]]]
    def to_pandas(self, table: str = "summary") -> Any: ...

def run(
    sweep: Union[str, PathLike[str], Mapping[str, Any]],
    backend: Optional[Backend] = None,
    precision: Optional[Precision] = None,
    out: Optional[Union[str, PathLike[str]]] = None,
    progress: Union[bool, None, Progress] = True,
) -> Result: ...
def step_batch(
    xy: npt.NDArray[np.float64],
    offsets: npt.NDArray[np.int64],
    tau: Union[float, npt.NDArray[np.float64]],
    steps: int,
    backend: Optional[Backend] = None,
    precision: Optional[Precision] = None,
) -> npt.NDArray[np.float64]: ...
def step_batch_full(
    xy: npt.NDArray[np.float64],
    offsets: npt.NDArray[np.int64],
    tau: Union[float, npt.NDArray[np.float64]],
    steps: int,
    backend: Optional[Backend] = None,
    precision: Optional[Precision] = None,
) -> Tuple[npt.NDArray[np.float64], Dict[str, np.ndarray]]: ...

class Solver:
    def __init__(
        self,
        xy: npt.NDArray[np.float64],
        offsets: npt.NDArray[np.int64],
        tau: Union[float, npt.NDArray[np.float64]],
        backend: Optional[Backend] = None,
        precision: Optional[Precision] = None,
    ) -> None: ...
    def advance(self, steps: int) -> None: ...
    def positions(self) -> npt.NDArray[np.float64]: ...
    def states(self) -> Dict[str, np.ndarray]: ...
    @property
    def backend(self) -> str: ...
    @property
    def precision(self) -> str: ...
    @property
    def device(self) -> str: ...
    def __len__(self) -> int: ...
