"""The unit of every parameter key a sweep can vary (docs/parameters.md, docs/fault_model.md
section 9), for the figures' axis labels: ``axis_label("friction.d_c")`` is ``friction.d_c
[m]``; a dimensionless key or a count has no bracket."""

from __future__ import annotations

__all__ = ["UNITS", "axis_label"]

UNITS: dict[str, str] = {
    "plant.mass": "kg/m^2", "plant.stiffness": "Pa/m", "plant.viscosity": "Pa s/m",
    "friction.law": "", "friction.area": "", "friction.normal_stress": "Pa",
    "friction.initial_slip": "m", "friction.allow_strengthening": "", "friction.d_c": "m",
    "friction.dmu": "", "friction.mu": "", "friction.mu_d": "", "friction.mu_k": "",
    "friction.mu_res": "", "friction.mu_s": "",
    "actuation.relation_matrix": "", "actuation.diffusion": "1/s",
    "actuation.well_pressure_min": "Pa", "actuation.well_pressure_max": "Pa",
    "actuation.effective_stress_margin": "Pa", "actuation.saturate": "",
    "control.lambda_delta": "Pa/m", "control.lambda_v": "Pa s/m", "control.lambda_xi": "Pa/m",
    "control.mu_min": "", "control.l_delta": "Pa/m", "control.l_v": "Pa s/m",
    "control.storage_weight": "Pa/m",
    "reference.d_max": "m", "reference.t_op": "s", "reference.well_weights": "",
    "observer.output": "", "observer.output_noise": "", "observer.L1": "", "observer.L2": "1/s",
    "observer.epsilon": "s",
    "observer.nominal_mass": "kg/m^2", "observer.nominal_stiffness": "Pa/m",
    "observer.nominal_viscosity": "Pa s/m",
    "geometry.element_x": "m", "geometry.element_z": "m",
    "fault.nx": "", "fault.nz": "", "fault.length": "m", "fault.depth": "m",
    "fault.out_of_plane_length": "m", "fault.shear_modulus": "Pa", "fault.density": "kg/m^3",
    "fault.poisson": "", "fault.normal_stress_gradient": "Pa/m",
    "fault.hydrostatic_gradient": "Pa/m", "fault.stress_cap": "Pa", "fault.damping_ratio": "",
    "fault.wells_x": "", "fault.wells_z": "", "fault.nominal_shear_modulus": "",
    "fault.nominal_density": "", "fault.nominal_length": "", "fault.nominal_damping": "",
    "fault.kernel": "", "fault.kernel_scale": "", "fault.kernel_refine": "",
    "fault.rescale": "", "fault.operator": "", "observer.sensors": "",
}
"""SI unit per ``SECTION.KEY`` ("" dimensionless, a count, a name or a flag)."""


def axis_label(key: str) -> str:
    """``key [unit]``, or the key alone when it has none."""
    unit = UNITS.get(key, "")
    return f"{key} [{unit}]" if unit else key
