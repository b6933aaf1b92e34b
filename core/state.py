"""The world state as structure of arrays: one (NF, C) float64 array plus a meta vector (SPEC §1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanechange.core import params as P
from lanechange.core.settings import ModelSettings


@dataclass
class State:
    """Fixed-capacity scene; slot 0 is the ego. Field rows are views, so kernels, filters and views share memory."""

    data: np.ndarray  # (NF, C)
    meta: np.ndarray  # (N_META,)

    @classmethod
    def empty(cls, settings: ModelSettings) -> State:
        data = np.zeros((P.NF, settings.capacity))
        meta = np.zeros(P.N_META)
        data[P.X, 0] = settings.ego_x
        data[P.Y, 0] = 1.0
        data[P.V, 0] = settings.ego_start_speed
        data[P.PRES, 0] = 1.0
        data[P.ID, 0] = 1.0
        data[P.TH0 :, 0] = P.NORMAL
        meta[P.M_NEXT_ID] = 2.0
        return cls(data, meta)

    def copy(self) -> State:
        return State(self.data.copy(), self.meta.copy())

    @property
    def capacity(self) -> int:
        return self.data.shape[1]

    @property
    def x(self) -> np.ndarray:
        return self.data[P.X]

    @property
    def y(self) -> np.ndarray:
        return self.data[P.Y]

    @property
    def v(self) -> np.ndarray:
        return self.data[P.V]

    @property
    def ydot(self) -> np.ndarray:
        return self.data[P.YD]

    @property
    def present(self) -> np.ndarray:
        return self.data[P.PRES] > 0.5

    @property
    def ids(self) -> np.ndarray:
        return self.data[P.ID].astype(np.int64)

    @property
    def theta(self) -> np.ndarray:
        """Behaviour matrix, shape (C, 8) (a view)."""
        return self.data[P.TH0 :].T

    @property
    def distance(self) -> float:
        return float(self.meta[P.M_DIST])

    @property
    def time(self) -> float:
        return float(self.meta[P.M_TIME])

    @property
    def steps(self) -> int:
        return int(self.meta[P.M_STEPS])

    def others(self) -> np.ndarray:
        """Slots of the present non-ego cars."""
        return np.nonzero(self.present[1:])[0] + 1

    def observation(self) -> State:
        """The physical state only: behaviour rows of the other cars are NaN (SPEC §6: theta is hidden)."""
        obs = self.copy()
        obs.data[P.TH0 :, 1:] = np.nan
        return obs

    def to_dict(self) -> dict:
        """JSON-ready summary of the present cars."""
        idx = np.nonzero(self.present)[0]
        return {
            "distance": self.distance,
            "time": self.time,
            "steps": self.steps,
            "cars": [
                {
                    "slot": int(i),
                    "id": int(self.data[P.ID, i]),
                    "x": float(self.x[i]),
                    "y": float(self.y[i]),
                    "v": float(self.v[i]),
                    "ydot": float(self.ydot[i]),
                    "ego": bool(i == 0),
                }
                for i in idx
            ],
        }
