"""ament_python package ev_agents: EV fleet, POMG environment, shared policy and the EV host node."""

from setuptools import find_packages, setup

PACKAGE = "ev_agents"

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
    description="EV fleet, POMG environment, shared policy and the EV host node.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["ev_host = ev_agents.node:main"]},
)
