# Types of the C extension module corral.cspace._fastsub (source: _fastsub.c).
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

_F = NDArray[np.float64]
_I = NDArray[np.int64]

def set_params(pivot_eps: float, ratio_tie: float, cert_feas_rel: float, cert_gap_rel: float,
               generic_step: float, null_direction_min: float, vertex_tight_rel: float,
               bland_after: int, max_iter: int, max_bases: int, /) -> None: ...
def subtract(A: _F, b: _F, ra: _I, V: _F, va: _I, C: _F, R: _F, G: _F, f: _F, feas: float,
             min_radius: float, rel_feas: float, guard_rel: float, merge_rel: float, /
             ) -> tuple[tuple[_F, _F, _I, _F, _I, _F, _F] | None, int]: ...
def decompose(A: _F, b: _F, ra: _I, V: _F, va: _I, C: _F, R: _F,
              obstacles: Sequence[tuple[_F, _F]], start: int, feas: float, min_radius: float,
              rel_feas: float, guard_rel: float, merge_rel: float, /
              ) -> tuple[tuple[_F, _F, _I, _F, _I, _F, _F] | None, int, int]: ...
def make_piece(A: _F, b: _F, min_radius: float, feas: float, rel_feas: float, guard_rel: float,
               merge_rel: float, /) -> tuple[NDArray[np.bool_], _F, _F, int]: ...
