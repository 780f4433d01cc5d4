"""Packaging beyond pyproject.toml: the top-level folders of shipped files (templates, static
files, migrations, protocols) become the subpackages ``app.templates`` and so on, with every
file in them as package data, so a wheel or an sdist carries them (app/shipped.py)."""

from setuptools import find_packages, setup

SHIPPED = ("templates", "static", "migrations", "study_protocols")  # as in app/shipped.py

setup(
    packages=[*find_packages(include=["app", "app.*"]), *(f"app.{d}" for d in SHIPPED)],
    package_dir={f"app.{d}": d for d in SHIPPED},
    package_data={
        "": ["*.yaml", "*.toml", "*.json", "*.ini", "*.mako"],
        **{f"app.{d}": ["**/*"] for d in SHIPPED},
        # the message catalogs (compiled when first used: no .mo file is shipped)
        "app.i18n": ["locale/*/LC_MESSAGES/*.po"],
    },
    exclude_package_data={"": ["__pycache__/*", "**/__pycache__/*", "*.pyc", "**/*.pyc"]},
)
