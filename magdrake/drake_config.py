"""Drake's config types embedded in the scenario (as in the MIT manipulation course's station):
their validation metadata, magdrake's defaults, and the fields that moved into them (config layer)."""

from pydrake.geometry import Rgba
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import SimulatorConfig
from pydrake.visualization import VisualizationConfig

__all__ = ['SAP_APPROXIMATIONS', 'DRAKE_CONFIG_FIELDS', 'MOVED_FIELDS', 'default_plant_config', 'default_simulator_config', 'default_visualization_config']


#: The SAP-based discrete contact approximations magdrake supports.
SAP_APPROXIMATIONS = ["sap", "lagged", "similar"]

#: Validation metadata (the keys of :mod:`magdrake.config_fields`) of the fields of Drake's config
#: classes, which are not dataclasses and so carry none of their own.  Every field of each class
#: is listed; ``magdrake.scenario_io`` checks the raw YAML against Drake's field names and types,
#: then these ranges and choices, by dotted path (``plant_config.time_step``).
DRAKE_CONFIG_FIELDS = {
    MultibodyPlantConfig: {
        "time_step": dict(unit="s", doc="MultibodyPlant discrete time step", gt=0.0, min=1e-5, max=0.05,
                          why="below 10 us a run takes hours of wall time; above 50 ms contact and control "
                              "are unstable (magdrake needs a discrete plant)"),
        "use_sampled_output_ports": dict(doc="Drake: output ports sampled at the plant step (true) or "
                                             "computed live from the state (false)"),
        "penetration_allowance": dict(unit="m", doc="Drake: penetration used to estimate point-contact "
                                      "stiffness where none is given (magdrake gives its own)", gt=0.0,
                                      max=1.0, why="a penetration of at most 1 m"),
        "stiction_tolerance": dict(unit="m/s", doc="Drake: slip speed of the regularised friction model",
                                   gt=0.0, max=1.0, why="a slip speed of at most 1 m/s"),
        "contact_model": dict(doc="Drake's contact model; magdrake's hydroelastic anatomy contact needs "
                                  "'hydroelastic_with_fallback' (docs/contact.md)",
                              choices=["point", "hydroelastic", "hydroelastic_with_fallback"]),
        "discrete_contact_approximation": dict(
            doc="Drake's discrete contact approximation (all use the SAP solver, which the implicit rod "
                "stiffness needs); 'lagged' suits point contact with wall_boxes (docs/contact.md)",
            choices=SAP_APPROXIMATIONS,
            why="Drake also accepts 'tamsi', but the continuum robot's implicit joint stiffness needs a "
                "SAP-based approximation"),
        "sap_near_rigid_threshold": dict(doc="Drake: SAP near-rigid regime threshold (0 switches it off)",
                                         min=0.0, max=1e3, why="Drake's default is 1; 0 disables it"),
        "contact_surface_representation": dict(doc="Drake: hydroelastic contact surface mesh",
                                               choices=["triangle", "polygon"]),
        "adjacent_bodies_collision_filters": dict(doc="Drake: filter collisions between bodies joined by "
                                                      "a joint"),
    },
    SimulatorConfig: {
        "integration_scheme": dict(doc="Drake: integrator of continuous states (magdrake's plant is "
                                       "discrete)",
                                   choices=["bogacki_shampine3", "cenic", "explicit_euler", "implicit_euler",
                                            "radau1", "radau3", "runge_kutta2", "runge_kutta3",
                                            "runge_kutta5", "semi_explicit_euler", "velocity_implicit_euler"]),
        "max_step_size": dict(unit="s", doc="Drake: largest integrator step", gt=0.0, max=1e4,
                              why="at most the longest duration"),
        "accuracy": dict(doc="Drake: integrator accuracy with error control", gt=0.0, max=1.0,
                         why="a relative accuracy"),
        "use_error_control": dict(doc="Drake: integrator error control"),
        "start_time": dict(unit="s", doc="Drake: initial time; magdrake runs start at 0", min=0.0, max=0.0,
                           why="duration, trajectories, logs and metrics count from t = 0"),
        "target_realtime_rate": dict(doc="pace to wall clock (1 = real time, 0 = as fast as possible)",
                                     min=0.0, max=1e3, why="a pace target, 0 (none) to 1000x real time"),
        "publish_every_time_step": dict(doc="Drake: publish after every step (magdrake's publishers are "
                                            "periodic)"),
    },
    VisualizationConfig: {
        "lcm_bus": dict(doc="Drake's LCM bus; not used: magdrake draws to Meshcat only", choices=["default"],
                        why="magdrake publishes no LCM"),
        "publish_period": dict(unit="s", doc="Meshcat update period of the geometry, contact and magdrake "
                               "arrows (also the replay keyframe period)", gt=0.0, min=1e-3, max=10.0,
                               why="from 1000 to 0.1 updates per second"),
        "publish_illustration": dict(doc="draw the illustration geometry"),
        "default_illustration_color": dict(doc="colour of illustration geometry that has none"),
        "publish_proximity": dict(doc="draw the collision (proximity) geometry, hidden until shown"),
        "default_proximity_color": dict(doc="colour of proximity geometry that has none"),
        "initial_proximity_alpha": dict(doc="opacity of the proximity geometry", min=0.0, max=1.0,
                                        why="an opacity"),
        "publish_contacts": dict(doc="draw contact force arrows (Drake's ContactVisualizer, scaled by magdrake)"),
        "publish_inertia": dict(doc="not used by magdrake (no inertia geometry is drawn)"),
        "enable_meshcat_creation": dict(doc="not used: magdrake opens a Meshcat only with --meshcat, "
                                            "outputs.meshcat or outputs.replay"),
        "delete_on_initialization_event": dict(doc="clear the drawn geometry when a simulation initialises"),
        "enable_alpha_sliders": dict(doc="Meshcat opacity sliders for the geometry"),
    },
    Rgba: {
        "rgba": dict(doc="red, green, blue, alpha", length=4, min=0.0, max=1.0, why="colour components"),
    },
}

#: Scenario fields that moved into Drake's configs: (class name, old field) -> new dotted path.
MOVED_FIELDS = {
    ("SimulationConfig", "time_step"): "plant_config.time_step",
    ("SimulationConfig", "contact_approximation"): "plant_config.discrete_contact_approximation",
    ("SimulationConfig", "realtime_rate"): "simulator_config.target_realtime_rate",
}


def default_plant_config() -> MultibodyPlantConfig:
    """magdrake's plant defaults: a 1 ms discrete step and the SAP solver (Drake's default
    approximation is 'lagged')."""
    return MultibodyPlantConfig(time_step=1e-3, discrete_contact_approximation="sap")


def default_simulator_config() -> SimulatorConfig:
    """Drake's defaults: as fast as possible (target_realtime_rate 0)."""
    return SimulatorConfig(target_realtime_rate=0.0, publish_every_time_step=False)


def default_visualization_config() -> VisualizationConfig:
    """magdrake's Meshcat defaults: 30 updates per second, proximity geometry (translucent orange
    when shown) and inertia off."""
    return VisualizationConfig(publish_period=1.0 / 30.0, publish_proximity=False, publish_inertia=False,
                               default_proximity_color=Rgba(0.8, 0.5, 0.2, 0.4))
