"""From trained torch networks to the torch-free model file the controller reads (``control.duration_model``).

Besides the weights, the file carries the *desired exit state* of §4.4: at run time the ``[out]`` inputs of a
network are not measured but chosen. They are taken from the expert's own exits: for each phase and each
exit variable, a least-squares line of its value against the exit forward speed ``v_cx[out]`` over the
unperturbed phases, evaluated at the commanded speed. ``v_cx[out]`` itself is the commanded speed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ballu_rt.control.duration_model import ControllerModel, DurationModel
from ballu_rt.learn.features import PHASES, Feature, StateDefinition
from ballu_rt.learn.segmentation import PhaseTable
from ballu_rt.learn.training import Normaliser, TrainResult, torch_arrays

SPEED = "v_cx"


def duration_model(model, norm: Normaliser, definition: StateDefinition, y_train: np.ndarray,
                   result: TrainResult | None = None) -> DurationModel:
    """Wrap a trained ``build_mlp`` network as a numpy ``DurationModel``."""
    weights, biases = torch_arrays(model)
    info: dict[str, Any] = result.to_json() if result is not None else {}
    return DurationModel(definition=definition, weights=weights, biases=biases,
                         x_mean=np.asarray(norm.x_mean, np.float64), x_std=np.asarray(norm.x_std, np.float64),
                         y_mean=norm.y_mean, y_std=norm.y_std,
                         duration_range_s=(float(np.min(y_train)), float(np.max(y_train))), info=info)


def desired_exit_reference(table: PhaseTable, definitions: dict[str, StateDefinition],
                           unperturbed_label: str = "perturbation"
                           ) -> dict[str, dict[str, tuple[float, float]]]:
    """Per phase, per exit variable: (intercept, slope per m/s) of its value against the exit speed."""
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for phase, definition in definitions.items():
        _, _, rows = table.matrix([], phase)
        if unperturbed_label in table.labels:
            calm = rows[table.labels[unperturbed_label][rows] == 0]
            rows = calm if calm.size >= 10 else rows
        speed = table.values(Feature(SPEED, "out"), rows)
        ref: dict[str, tuple[float, float]] = {SPEED: (0.0, 1.0)}
        for f in definition.features:
            if f.is_desired and f.variable != SPEED:
                val = table.values(f, rows)
                a = np.column_stack([np.ones_like(speed), speed])
                coef, *_ = np.linalg.lstsq(a, val, rcond=None)
                ref[f.variable] = (float(coef[0]), float(coef[1]))
        out[phase] = ref
    return out


def nominal_values(table: PhaseTable) -> dict[str, float]:
    """Median durations per phase: the history the controller assumes before it has one of its own."""
    return {f"t_{ph}_s": float(np.median(table.duration_s[table.usable(ph)])) for ph in PHASES}


def controller_model(models: dict[str, DurationModel], table: PhaseTable,
                     provenance: dict[str, Any]) -> ControllerModel:
    definitions = {ph: m.definition for ph, m in models.items()}
    return ControllerModel(models=models, desired_exit=desired_exit_reference(table, definitions),
                           nominal=nominal_values(table), provenance=provenance)
