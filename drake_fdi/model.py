"""The monitor's model of a plant: its inertial parameters (a plant context) and friction.

Every monitor block takes the model as a context of the monitored plant's own
MultibodyPlant (``plant_context=``) and a friction model (``friction``). This module
builds such models for studies of model error.
"""

from __future__ import annotations

from pydrake.multibody.tree import BodyIndex, SpatialInertia

from drake_fdi._validation import check_finite_positive

__all__ = ["scaled_inertia_context"]


def scaled_inertia_context(plant, factor: float):
    """A context of ``plant`` with every body's mass and rotational inertia × factor.

    The centres of mass stay where they are. Use it as the ``plant_context`` of a
    monitor whose model is off by ``factor − 1`` (a model-error study).
    """
    factor = check_finite_positive("factor", factor)
    context = plant.CreateDefaultContext()
    for index in range(1, plant.num_bodies()):  # body 0 is the world
        body = plant.get_body(BodyIndex(index))
        m = body.default_spatial_inertia()
        body.SetSpatialInertiaInBodyFrame(
            context,
            SpatialInertia(m.get_mass() * factor, m.get_com(), m.get_unit_inertia()),
        )
    return context
