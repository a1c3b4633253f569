from setuptools import setup

PACKAGE = "dvsa_control"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "control", "osqp"],
    zip_safe=True,
    maintainer="dvsa developers",
    maintainer_email="dvsa@example.com",
    description="DVSA tracking control: cubic trajectories, gain-scheduled LQR servo, computed torque",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller = dvsa_control.controller_node:main",
            "lqr_controller = dvsa_control.controller_node:lqr_main",
            "ctc_controller = dvsa_control.controller_node:ctc_main",
            "mpc_controller = dvsa_control.controller_node:mpc_main",
        ],
        # The same nodes for dvsa_container (composition), as rclcpp_components registers them.
        "dvsa.components": ["controller = dvsa_control.controller_node:ControllerNode"],
        # The built-in controllers register like any plugin (dvsa_control.registry).
        "dvsa.controllers": [
            "lqr = dvsa_control.lqr:LqrServo",
            "ctc = dvsa_control.ctc:ComputedTorque",
            "mpc = dvsa_control.mpc:MpcController",
        ],
    },
)
