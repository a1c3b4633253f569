from setuptools import setup

PACKAGE = "dvsa_common"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "pyyaml"],
    zip_safe=True,
    maintainer="dvsa developers",
    maintainer_email="dvsa@example.com",
    description="What every dvsa package shares: names, QoS, parameter declaration, diagnostics, service calls",
    license="Apache-2.0",
)
