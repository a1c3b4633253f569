from setuptools import setup

PACKAGE = "dvsa_ident"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "scipy"],
    zip_safe=True,
    maintainer="dvsa developers",
    maintainer_email="dvsa@example.com",
    description="DVSA parameter identification: log-decrement and sine-fit estimators, identifier node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "identifier = dvsa_ident.identifier_node:main",
        ],
        # The same nodes for dvsa_container (composition), as rclcpp_components registers them.
        "dvsa.components": ["identifier = dvsa_ident.identifier_node:IdentifierNode"],
    },
)
