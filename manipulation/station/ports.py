"""The station's port names, in one place.

A real station (over LCM) and a simulated one export the same hardware ports; the simulation
adds a few more that no real robot has. A student who builds only on HARDWARE ports can run
their diagram unchanged on the robot.
"""

HARDWARE_INPUT_PORTS = {
    # name: size
    "iiwa_position": 7,  # commanded joint positions (rad)
    "iiwa_feedforward_torque": 7,  # added to the driver's torque (N m)
    "wsg_position": 1,  # commanded finger separation (m)
    "wsg_force_limit": 1,  # maximum grip force (N)
}

HARDWARE_OUTPUT_PORTS = {
    "iiwa_position_commanded": 7,
    "iiwa_position_measured": 7,
    "iiwa_velocity_estimated": 7,
    "iiwa_state_estimated": 14,
    "iiwa_torque_commanded": 7,
    "iiwa_torque_measured": 7,
    "iiwa_torque_external": 7,
    "wsg_state_measured": 2,  # finger separation (m) and its rate (m/s)
    "wsg_force_measured": 1,  # grip force (N)
}

# Per camera (abstract image ports): hardware has the colour and depth images.
CAMERA_HARDWARE_PORTS = ("camera_{name}_rgb_image", "camera_{name}_depth_image")

# Simulation only: ground truth a real robot does not give you. Lean on these in tests and
# visualization, never in a controller you want to run on hardware.
CAMERA_SIMULATION_ONLY_PORTS = ("camera_{name}_label_image",)
SIMULATION_ONLY_OUTPUT_PORTS = (
    "query_object",  # SceneGraph's geometry queries (for visualizers)
    "contact_results",  # contact forces (for the contact visualizer)
    "plant_continuous_state",  # the plant's full state, objects included (ground truth)
    "body_poses",  # every body's pose in the world (ground truth)
)


def camera_ports(name: str, simulation: bool = True) -> list[str]:
    """The output port names of camera `name`."""
    patterns = CAMERA_HARDWARE_PORTS + (CAMERA_SIMULATION_ONLY_PORTS if simulation else ())
    return [p.format(name=name) for p in patterns]
