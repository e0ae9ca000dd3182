"""ament_python package tso_node: Stage 1: modified 6-bus case, frequency-constrained unit commitment, FR pricing, frequency dynamics, TSO node."""

from setuptools import find_packages, setup

PACKAGE = "tso_node"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="tsodso maintainers",
    maintainer_email="maintainers@tsodso.org",
    description="Stage 1: modified 6-bus case, frequency-constrained unit commitment, FR pricing, frequency dynamics, TSO node.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["tso_node = tso_node.node:main"]},
)
