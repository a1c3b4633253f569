from setuptools import setup

PACKAGE = "dvsa_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "pyyaml"],
    zip_safe=True,
    maintainer="dvsa developers",
    maintainer_email="dvsa@example.com",
    description="Emulated discrete variable stiffness actuator: model, plant node, clutch manager",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "plant = dvsa_sim.plant_node:main",
            "clutch_manager = dvsa_sim.clutch_manager_node:main",
        ],
        # The same nodes for dvsa_container (composition), as rclcpp_components registers them.
        "dvsa.components": ["plant = dvsa_sim.plant_node:PlantNode", "clutch_manager = dvsa_sim.clutch_manager_node:ClutchManagerNode"],
    },
)
