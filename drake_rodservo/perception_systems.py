"""LeafSystems around the perception and feature cores, updated at the camera rate.

Each holds its result in discrete state (so outputs never feed through) and keeps the last
good result with ``valid`` = 0 when a frame yields no rod: a controller downstream sees a
flag, never a crash or a NaN. Stages run at the camera period with small offsets, so that
one camera frame flows through extractor, features, estimator and controller in a period.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_rodservo.features import FeatureBasis, FeatureError, fit
from drake_rodservo.perception import PerceptionError, PerceptionParams, extract_centerline


class CenterlineExtractor(LeafSystem):
    """RGBA camera image -> ordered rod centerline c (2N px), rho (N), marker, valid.

    .. pydrake_system::

        name: CenterlineExtractor
        input_ports:
        - color_image
        output_ports:
        - centerline
        - rho
        - marker
        - valid
    """

    def __init__(self, params: PerceptionParams, period: float, offset: float = 0.0):
        super().__init__()
        self._params = params
        n = params.num_points
        self.image_port = self.DeclareAbstractInputPort(
            "color_image", AbstractValue.Make(ImageRgba8U())
        )
        self._centerline = self.DeclareDiscreteState(2 * n)
        self._rho = self.DeclareDiscreteState(np.linspace(0, 1, n))
        self._marker = self.DeclareDiscreteState(2)
        self._valid = self.DeclareDiscreteState(1)
        self._failures = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareStateOutputPort("centerline", self._centerline)
        self.DeclareStateOutputPort("rho", self._rho)
        self.DeclareStateOutputPort("marker", self._marker)
        self.DeclareStateOutputPort("valid", self._valid)
        self.DeclareStateOutputPort("failures", self._failures)
        self.last_error: str | None = None  # for messages only; the state is in the Context

    def _update(self, context, state):
        image = self.image_port.Eval(context)
        try:
            c = extract_centerline(np.asarray(image.data), self._params)
        except PerceptionError as e:
            self.last_error = str(e)
            state.get_mutable_vector(self._valid).SetAtIndex(0, 0.0)
            failures = state.get_mutable_vector(self._failures)
            failures.SetAtIndex(0, failures.GetAtIndex(0) + 1)
            return
        state.get_mutable_vector(self._centerline).SetFromVector(c.flat)
        state.get_mutable_vector(self._rho).SetFromVector(c.rho)
        if c.marker is not None:
            state.get_mutable_vector(self._marker).SetFromVector(c.marker)
        state.get_mutable_vector(self._valid).SetAtIndex(0, 1.0)


class ShapeFeatureSystem(LeafSystem):
    """Centerline c, rho, valid -> features s = pinv(B(rho)) c (eq. 7), residual, valid.

    .. pydrake_system::

        name: ShapeFeatureSystem
        input_ports:
        - centerline
        - rho
        - valid
        output_ports:
        - features
        - residual
        - valid
    """

    def __init__(self, basis: FeatureBasis, num_points: int, period: float, offset: float = 0.0):
        super().__init__()
        self._basis = basis
        self.centerline_port = self.DeclareVectorInputPort("centerline", 2 * num_points)
        self.rho_port = self.DeclareVectorInputPort("rho", num_points)
        self.valid_in_port = self.DeclareVectorInputPort("valid", 1)
        self._features = self.DeclareDiscreteState(basis.size)
        self._residual = self.DeclareDiscreteState(1)
        self._valid = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareStateOutputPort("features", self._features)
        self.DeclareStateOutputPort("residual", self._residual)
        self.DeclareStateOutputPort("valid", self._valid)

    def _update(self, context, state):
        if self.valid_in_port.Eval(context)[0] < 0.5:
            state.get_mutable_vector(self._valid).SetAtIndex(0, 0.0)
            return
        points = np.asarray(self.centerline_port.Eval(context)).reshape(-1, 2)
        try:
            result = fit(points, self.rho_port.Eval(context), self._basis)
        except FeatureError:
            state.get_mutable_vector(self._valid).SetAtIndex(0, 0.0)
            return
        state.get_mutable_vector(self._features).SetFromVector(result.features)
        state.get_mutable_vector(self._residual).SetAtIndex(0, result.residual)
        state.get_mutable_vector(self._valid).SetAtIndex(0, 1.0)
