"""Scenario files in TOML: dB and dBm in the file, SI inside.

A file holds any subset of the scenario's fields, grouped in the sections of their metadata
(``[system]``, ``[channel]``, ...); a field left out keeps its default, so a file can be as short
as the one parameter a study changes. Noise powers are written in dBm (key ``noise_at_uav_dbm``);
everything else is in the unit its key ends with. Unknown sections or keys are errors.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from model.atomic import atomic_write_text, read_utf8_text
from model.scenario import Scenario, ScenarioError, shown_as_toml
from model.units import dbm_to_watt, watt_to_dbm

__all__ = ["load_scenario", "save_scenario", "scenario_from_mapping", "scenario_to_toml"]

_SECTION_TITLES = {
    "system": "System and time slots",
    "channel": "Ground-to-air channel (Section II-A)",
    "users": "Ground users and their tasks",
    "uav": "The UAV server",
    "propulsion": "Rotary-wing propulsion, Zeng et al. 2019",
    "security": "Jammer and eavesdropper",
    "cost": "Cost weights (eq. AverCost)",
    "reward": "Reward constants of the DRL environment (Table IV)",
}


def _file_key(f: dataclasses.Field) -> str:
    if f.metadata["file_unit"] == "dBm":
        return f.name.removesuffix("_w") + "_dbm"
    return f.name


def _file_fields() -> dict[str, dict[str, dataclasses.Field]]:
    sections: dict[str, dict[str, dataclasses.Field]] = {name: {} for name in _SECTION_TITLES}
    for f in dataclasses.fields(Scenario):
        sections[f.metadata["section"]][_file_key(f)] = f
    return sections


def scenario_from_mapping(data: dict, where: str = "scenario") -> Scenario:
    """A scenario from a parsed TOML mapping (sections of keys); defaults for what is missing.

    Raises
    ------
    ScenarioError
        For an unknown section or key, a dBm value that is not a finite number, or any field
        the scenario rejects (the message names the field, the value and the allowed range).
    """
    sections = _file_fields()
    values = {}
    for section, entries in data.items():
        if section not in sections:
            raise ScenarioError(
                f"{where}: unknown section [{section}]; allowed: "
                + ", ".join(f"[{name}]" for name in sections)
            )
        if not isinstance(entries, dict):
            raise ScenarioError(f"{where}: [{section}] must be a table of keys, not {entries!r}")
        known = sections[section]
        for key, value in entries.items():
            if key not in known:
                home = [name for name, keys in sections.items() if key in keys]
                hint = f" (it belongs in [{home[0]}])" if home else ""
                raise ScenarioError(
                    f"{where}: unknown key '{key}' in [{section}]{hint}; allowed keys: "
                    + ", ".join(known)
                )
            f = known[key]
            if f.metadata["file_unit"] == "dBm":
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or not np.isfinite(value)
                ):
                    raise ScenarioError(
                        f"{where}: scenario field '{key}' = {shown_as_toml(value)} must be a "
                        "finite number of dBm"
                    )
                value = float(dbm_to_watt(value))
            values[f.name] = value
    try:
        return Scenario(**values)
    except ScenarioError as error:
        raise ScenarioError(f"{where}: {error}") from None


# A scenario file is a few kilobytes (`uavmec scenario new` writes about 6 KB with a comment per
# field, a thousand users' positions add about 30 KB); a larger file is refused before it is
# parsed, as parsing tens of megabytes of TOML takes minutes and hundreds of MB.
MAX_SCENARIO_FILE_BYTES = 1 << 20


def load_scenario(path) -> Scenario:
    """Read a scenario file (see the module docstring): UTF-8 text, a byte-order mark allowed.

    Raises
    ------
    ScenarioError
        For a file that cannot be read, is not UTF-8 text or not TOML, or holds a value the
        scenario rejects (see `scenario_from_mapping`).
    """
    path = Path(path)
    text = read_utf8_text(
        path,
        ScenarioError,
        "scenario file",
        "TOML, which is UTF-8 text",
        max_bytes=MAX_SCENARIO_FILE_BYTES,
    )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path}: not valid TOML: {error}") from error
    except RecursionError:  # arrays or tables nested thousands deep: no scenario is
        raise ScenarioError(
            f"{path}: nested too deeply to read (arrays or tables inside one another thousands "
            "of levels deep); a scenario file has [sections] of keys and lists of numbers"
        ) from None
    return scenario_from_mapping(data, str(path))


def _toml_value(value) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        if value != 0.0 and not 1e-3 <= abs(value) < 1e5:
            # Shortest exact form in scientific notation: 1e+06 rather than 1000000.0.
            return np.format_float_scientific(value, unique=True, trim="-")
        return repr(value)
    return str(value)


def scenario_to_toml(scenario: Scenario) -> str:
    """The scenario as a commented TOML file that `load_scenario` reads back to an equal one."""
    lines = [
        "# uavmec scenario. Every key is optional: a key left out keeps its default.",
        "# Units are in the key's name; noise powers are in dBm, everything else in SI.",
    ]
    for section, fields in _file_fields().items():
        lines += ["", f"# --- {_SECTION_TITLES[section]} ---", f"[{section}]"]
        for key, f in fields.items():
            value = getattr(scenario, f.name)
            unit = f.metadata["unit"]
            if f.metadata["file_unit"] == "dBm":
                value = float(watt_to_dbm(value))
                unit = "dBm"
            lines.append(f"# {f.metadata['doc']} [{unit}] Source: {f.metadata['source']}.")
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def save_scenario(scenario: Scenario, path, *, overwrite: bool = False) -> None:
    """Write `scenario_to_toml` to `path` atomically; refuses to replace a file unless asked."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; give --force to replace it (Python: overwrite=True)")
    atomic_write_text(path, scenario_to_toml(scenario))
