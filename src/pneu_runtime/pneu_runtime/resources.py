"""Where a package's ``config/`` files are: the source tree when run from it, else the share
directory colcon installed (found through the ament index)."""

from pathlib import Path


def config_file(package: str, module_file: str, name: str) -> Path:
    """Path of ``config/<name>`` of ``package``, whose module ``module_file`` asks."""
    source = Path(module_file).resolve().parent.parent / 'config' / name
    if source.exists():
        return source
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package)) / 'config' / name
