"""Strain protocols: deformation gradients, schedules of steps, and the runner that deforms,
advances the viscoelastic history, minimises and records every step."""
