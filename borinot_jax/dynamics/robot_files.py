"""Finding robot files (URDFs, meshes) that installed packages ship as data.

Robot descriptions such as Borinot's come from `example-robot-data`, a data-only wheel: it
installs its robots under ``site-packages/cmeel.prefix/share/example-robot-data/robots/`` and,
since 4.4, ships no Python module; the loaders live in another distribution
(`example-robot-data-loaders`) that pins an older data release and is not needed here. We
therefore never import a loader. A platform file names the distribution and the file's path
inside its data (``{package: example-robot-data, file: robots/borinot_description/urdf/...}``)
and :func:`find_package_file` locates it through the distribution's installed file list
(``importlib.metadata``), falling back to the usual install prefixes (``share/<package>/``
under ``sys.prefix``, ``CONDA_PREFIX``, ``AMENT_PREFIX_PATH``, ``CMAKE_PREFIX_PATH``, and
cmeel's ``cmeel.prefix`` beside every ``sys.path`` entry). A later reorganisation of the wheel
(another prefix, a split) keeps working as long as the file is installed somewhere under a
path ending in the same relative path.

:func:`mesh_package_dirs` gives the folders that resolve a URDF's ``package://NAME/...`` mesh
URIs, the ``package_dirs`` argument of Pinocchio's geometry loaders.

Nothing here imports Pinocchio or JAX.
"""

from __future__ import annotations

import importlib.metadata as metadata
import os
import re
import sys
from pathlib import Path


class RobotFileNotFound(LookupError):
    """A robot file could not be found; the message names the package and what to install."""


def find_package_file(package: str, relative: str) -> Path:
    """The installed file ``relative`` (e.g. ``robots/x/urdf/x.urdf``) of distribution ``package``.

    Raises:
      RobotFileNotFound: naming the package (and the pip command) when it is not installed, or
        the file and the installed version when the package lacks it.
    """
    if not package.strip() or any(c in package for c in "/\\\0"):
        raise RobotFileNotFound(f"expected the name of an installed Python distribution, got {package!r}")
    relative = relative.strip().strip("/").replace("\\", "/")
    if not relative or ".." in relative.split("/"):
        raise RobotFileNotFound(f"expected a relative path inside the package's data, got {relative!r}")
    found = _from_distribution(package, relative)
    if found is not None:
        return found
    for root in _prefix_candidates(package):
        path = root / relative
        if path.is_file():
            return path.resolve()
    try:
        version = metadata.version(package)
    except (metadata.PackageNotFoundError, ValueError):
        raise RobotFileNotFound(
            f"the robot files come from the Python package {package!r}, which is not installed "
            f"(pip install {package!r}, or name a URDF file with {{path: ...}})"
        ) from None
    raise RobotFileNotFound(
        f"{package} {version} is installed but has no file {relative!r} "
        f"(looked in its installed files and under share/{package}/ of the install prefixes)"
    )


def _from_distribution(package: str, relative: str) -> Path | None:
    try:
        files = metadata.distribution(package).files or []
    except (metadata.PackageNotFoundError, ValueError):
        return None
    suffix = "/" + relative

    def matches(f) -> bool:
        name = str(f).replace("\\", "/")
        return name == relative or name.endswith(suffix)

    # Shortest installed path first: the canonical copy if a wheel ever ships two.
    for f in sorted(filter(matches, files), key=lambda f: len(str(f))):
        path = Path(f.locate())
        if path.is_file():
            return path.resolve()
    return None


def _prefix_candidates(package: str) -> list[Path]:
    prefixes = [Path(sys.prefix), Path(sys.base_prefix)]
    for var in ("CONDA_PREFIX", "AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        prefixes += [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p]
    prefixes += [Path(p) / "cmeel.prefix" for p in sys.path if p]
    seen, roots = set(), []
    for prefix in prefixes:
        root = prefix / "share" / package
        if root not in seen:
            seen.add(root)
            roots.append(root)
    return roots


_PACKAGE_URI = re.compile(r"""filename\s*=\s*["']package://([^/"']+)/([^"']*)["']""")


def mesh_uris(urdf: str | Path) -> list[tuple[str, str]]:
    """The ``package://NAME/REST`` mesh references of a URDF, as (NAME, REST) pairs."""
    return _PACKAGE_URI.findall(Path(urdf).read_text(errors="replace"))


def mesh_package_dirs(urdf: str | Path) -> tuple[str, ...]:
    """Folders under which this URDF's ``package://NAME/...`` URIs resolve (``<dir>/NAME/...``).

    A package folder is an ancestor of the URDF named NAME (the layout of example-robot-data and
    of ROS packages); its parent is returned. Empty when the URDF names no packages.
    """
    urdf = Path(urdf).resolve()
    dirs: list[str] = []
    for name in dict.fromkeys(n for n, _ in mesh_uris(urdf)):
        for ancestor in urdf.parents:
            if ancestor.name == name:
                parent = str(ancestor.parent)
                if parent not in dirs:
                    dirs.append(parent)
                break
    return tuple(dirs)


def resolve_mesh(name: str, rest: str, package_dirs: tuple[str, ...]) -> Path | None:
    """The file a ``package://name/rest`` URI points to, or None."""
    for d in package_dirs:
        path = Path(d) / name / rest
        if path.is_file():
            return path
    return None
