# Types of the C extension module corral.geometry._smalllp (source: _smalllp.c).
import numpy as np
from numpy.typing import NDArray

def set_params(pivot_eps: float, ratio_tie: float, cert_feas_rel: float, cert_gap_rel: float,
               generic_step: float, null_direction_min: float, vertex_tight_rel: float,
               bland_after: int, max_iter: int, max_bases: int, /) -> None: ...
def solve_blocks(M: NDArray[np.float64], b: NDArray[np.float64], starts: NDArray[np.int64],
                 X: NDArray[np.float64], ok: NDArray[np.bool_], /) -> None: ...
def enumerate_bases(A: NDArray[np.float64], b: NDArray[np.float64], x0: NDArray[np.float64], /
                    ) -> tuple[NDArray[np.float64], NDArray[np.int64], bool]: ...
def merge_copies(V: NDArray[np.float64], codes: NDArray[np.int64], merge_rel: float, /
                 ) -> NDArray[np.float64]: ...

# graph._kernel_params: 7 decision constants, and the lateral centres' least room (optional)
_Params = (tuple[float, float, float, float, float, float, float]
           | tuple[float, float, float, float, float, float, float, float])
_F = NDArray[np.float64]
_I = NDArray[np.int64]
_B = NDArray[np.bool_]

def lateral_regions(As: list[_F], bs: list[_F], Vs: list[_F], key: _I, sid: _I, want: _B | None,
                    theta: float, params: _Params, /
                    ) -> tuple[_I, _I, _I, _I, _I, _F, _F, _F, _F, _F, _F, _F, _B, int]: ...
def rotational_regions(As_k: list[_F], bs_k: list[_F], Vs_k: list[_F], index_k: _I,
                       As_n: list[_F], bs_n: list[_F], Vs_n: list[_F], index_n: _I,
                       margin: float, theta: float, params: _Params, /
                       ) -> tuple[_I, _I, _I, _I, _I, _F, _F, _F, _F, _F, _B, int]: ...
def exit_balls(A: _F, b: _F, starts: _I, N: _F | None, off: _F | None, params: _Params,
               X: _F, ok: _B, worst: _F, /) -> None: ...
def edge_table(batches: list[tuple[bool, _I, _I, _I, _F, _F, _F | None, _F | None, float,
                                  float, _F, _F]], remap: _I, /
               ) -> tuple[_I, _I, _B, _I, _F, _F, _F, _F, _F, _F, _F]: ...
def region_rows(As: list[_F], bs: list[_F], first: _I, second: _I, skip: _I, lateral: _B, /
                ) -> tuple[_F, _F, _I, _F, _F]: ...
