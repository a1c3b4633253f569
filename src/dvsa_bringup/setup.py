from setuptools import setup

PACKAGE = "dvsa_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE, f"{PACKAGE}.bag", f"{PACKAGE}.testing"],
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "matplotlib", "pyyaml", "rosbags", "mcap", "zstandard", "rich"],
    zip_safe=True,
    maintainer="dvsa developers",
    maintainer_email="dvsa@example.com",
    description="The dvsa command (orchestration), recorder, analysis and paper reproduction",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "dvsa = dvsa_bringup.command:main",
            "recorder = dvsa_bringup.recorder_node:main",
            "dvsa_container = dvsa_bringup.container:main",
        ],
        # The same nodes for dvsa_container (composition), as rclcpp_components registers them.
        "dvsa.components": ["recorder = dvsa_bringup.recorder_node:RecorderNode"],
        # The test kit (dvsa_bringup/testing.py): named as its module, so that a conftest's
        # `pytest_plugins = ["dvsa_bringup.testing"]` and this entry point never register it twice.
        "pytest11": ["dvsa_bringup.testing = dvsa_bringup.testing"],
    },
)
