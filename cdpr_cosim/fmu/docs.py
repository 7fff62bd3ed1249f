"""documentation/index.html of an exported FMU: its interface table, its conventions and its default geometry.

The page is generated from the same variable table (and the same resolved start values) as the archive's
modelDescription.xml, so it cannot disagree with it. It is plain HTML without scripts or external files.
"""

from __future__ import annotations

from html import escape

from cdpr_cosim import __version__
from cdpr_cosim.fmu.variables import ModelSpec

_CONVENTIONS = [
    "Pose X = [x, y, z, alpha, beta, gamma] (m, m, m, rad, rad, rad) in the base frame: origin at a floor "
    "corner of the room, z up.",
    "Orientation R = Rz(gamma) Ry(beta) Rx(alpha) (Euler angles alpha about x, then beta about y, then gamma "
    "about z, composed right to left); the rates dalpha, dbeta, dgamma are the Euler angle rates, not the "
    "angular velocity (omega = E(theta) theta_dot).",
    "Reference point: the <b>combined centre of mass</b> of platform and payload; x, y, z are its position "
    "and the attachment points attach[i] are body-frame vectors relative to it, so the Newton-Euler equations "
    "are exact. Inertia is about that point, in the body frame.",
    "Gravity g acts along <b>-z</b>.",
    "Cables are massless, straight and rigid and can only pull: a negative tension acts as 0 N.",
    "Cable i runs from anchor[i] (base frame) to attach[i] (body frame).",
]
#: the conventions of an FMU that differ from the rigid plant's (model identifier -> list)
_OWN_CONVENTIONS = {
    "cdpr_winch": [
        "One cable's winch: drum, gearbox (gear_ratio = motor speed / drum speed) and motor on one rigid shaft.",
        "drum_angle and drum_speed are positive <b>paying cable out</b> (rest_length grows); a positive "
        "motor_torque <b>reels cable in</b>; tension pulls cable off the drum.",
        "Friction torques are drum-side; the Coulomb term is smoothed as coulomb_friction * tanh(drum_speed / "
        "coulomb_speed).",
        "Inputs are held constant over a communication step (zero-order hold).",
    ],
    "cdpr_drive": [
        "One cable's tension loop: motor_torque = ((1 + tension_gain) r tension_command - tension_gain r tension "
        "+ integral_gain r tension_error_integral + stretch_damping (r drum_speed - cable_length_rate) - "
        "viscous_friction drum_speed - coulomb_friction tanh(drum_speed / coulomb_speed)) / gear_ratio, with r the "
        "drum_radius.",
        "drum_speed is positive <b>paying cable out</b>; a positive motor_torque <b>reels cable in</b>.",
        "motor_torque is direct feedthrough of the inputs; tension_error_integral sums tension_command - tension "
        "over the communication steps (the inputs at each step's start).",
    ],
    "cdpr_plant_elastic": [c for c in _CONVENTIONS if not c.startswith("Cables are")] + [
        "Cables are massless, straight and elastic (Kelvin-Voigt) and can only pull: tension[i] = max(0, "
        "(stiffness[i] (L - l0) + damping[i] (dL/dt - dl0/dt)) / l0), 0 when slack (L &lt;= l0), L the chord "
        "cable_length[i], l0 the rest length.",
        "rest_length[i] is the rest length at the instant it is set and rest_length_rate[i] its rate from then "
        "on: the FMU extrapolates linearly until they are set again.",
    ],
}


def _fmt(value: float | None) -> str:
    if value is None:
        return ""
    return f"{value:.10g}"


def _geometry_rows(starts: dict[str, float], ncables: int = 4) -> list[str]:
    rows = []
    for i in range(1, ncables + 1):
        anchor = [starts.get(f"anchor[{i}].{c}") for c in "xyz"]
        attach = [starts.get(f"attach[{i}].{c}") for c in "xyz"]
        if None in anchor or None in attach:
            return []
        rows.append(f"<tr><td>{i}</td><td>({', '.join(_fmt(v) for v in anchor)})</td>"
                    f"<td>({', '.join(_fmt(v) for v in attach)})</td></tr>")
    return rows


def documentation_html(spec: ModelSpec, starts: dict[str, float], fmi_version: str = "2.0",
                       overrides: dict[str, float] | None = None, robot_note: str | None = None) -> str:
    """The text of documentation/index.html for ``spec`` with the resolved start values ``starts``.

    ``overrides`` (name -> value) are the values given at export time; they are listed separately.
    ``robot_note`` (HTML) says which robot file the values come from, instead of the default preset's text.
    """
    n = spec.ncables
    ident = escape(spec.model_identifier)
    rows = []
    for var in spec.variables:
        unit = var.unit if var.type == "Real" else "(none: Boolean)" if var.type == "Boolean" else ""
        rows.append(
            "<tr>"
            f"<td><code>{escape(var.name)}</code></td><td>{var.type}</td><td>{var.causality}</td>"
            f"<td>{var.variability}</td><td>{escape(unit or '')}</td><td>{_fmt(starts.get(var.name))}</td>"
            f"<td>{escape(var.description)}</td></tr>")
    geometry = _geometry_rows(starts, n)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{ident}: documentation</title>",
        "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto;line-height:1.4}"
        "table{border-collapse:collapse}td,th{border:1px solid #aaa;padding:2px 6px;text-align:left;"
        "vertical-align:top}th{background:#eee}code{white-space:nowrap}</style>",
        "</head><body>",
        f"<h1>{ident}</h1>",
        f"<p>{escape(spec.description)}.</p>",
        f"<p>FMI {escape(fmi_version)}, interfaces: {escape(', '.join(spec.interfaces))}. Generated by "
        f"cdpr-cosim {escape(__version__)} from the model's variable table; the C sources are in "
        "<code>sources/</code>.</p>",
        "<h2>Conventions</h2><ul>" + "".join(
            f"<li>{c}</li>" for c in _OWN_CONVENTIONS.get(spec.model_identifier, _CONVENTIONS)) + "</ul>",
    ]
    if fmi_version == "3.0" and any("[" in v.name for v in spec.variables):  # a model with indexed families
        parts.append(
            f"<p>FMI 3.0: each complete indexed family below (<code>tension[1]</code> .. <code>tension[{n}]</code>, "
            f"<code>anchor[1].x</code> .. <code>anchor[{n}].z</code>, ...) is <b>one array variable</b> in "
            f"modelDescription.xml (<code>tension</code>, dimension {n}; <code>anchor</code>, {n} x 3 row-major, so "
            "<code>anchor[1].y</code> is element [1][2]); <code>time</code> is the independent variable.</p>")
    if geometry:
        parts += [
            "<h2>Geometry (the values baked into this FMU)</h2>",
            f"<p>Total moving mass {_fmt(starts.get('mass'))} kg; inertia about the combined centre of mass, "
            f"body frame: diag({_fmt(starts.get('inertia.xx'))}, {_fmt(starts.get('inertia.yy'))}, "
            f"{_fmt(starts.get('inertia.zz'))}) kg m^2 (off-diagonal {_fmt(starts.get('inertia.xy'))}, "
            f"{_fmt(starts.get('inertia.xz'))}, {_fmt(starts.get('inertia.yz'))}); g = {_fmt(starts.get('g'))} "
            "m/s^2.</p>",
            robot_note or "<p>The defaults, before any value given at export, are the preset <code>crossed</code>: "
            "room 5 m x 5 m x 3 m, anchors at the four top corners, a "
            "0.5 m x 0.5 m plate whose cables 2 and 4 cross (cable 1 -> corner c1, 2 -> c4, 3 -> c3, 4 -> c2), "
            "platform 10 kg and payload 20 kg.</p>",
            "<table><tr><th>cable</th><th>anchor [m], base frame</th>"
            "<th>attachment point [m], body frame, from the combined CoM</th></tr>",
            *geometry, "</table>",
        ]
    if spec.equilibrium_at and not robot_note:
        x, y, z, gamma = spec.equilibrium_at
        parts.append(f"<p>Start values marked as equilibrium values are the static equilibrium at (x, y, z) = "
                     f"({_fmt(x)}, {_fmt(y)}, {_fmt(z)}) m, gamma = {_fmt(gamma)} rad for this geometry.</p>")
    if overrides:
        parts.append("<h2>Values given at export</h2><ul>" + "".join(
            f"<li><code>{escape(k)}</code> = {_fmt(v)}</li>" for k, v in overrides.items()) + "</ul>")
    parts += [
        "<h2>Interface</h2>",
        "<table><tr><th>name</th><th>type</th><th>causality</th><th>variability</th><th>unit</th>"
        "<th>start</th><th>description</th></tr>",
        *rows,
        "</table>",
        "<p>Units: dimensionless Real variables have unit <code>1</code>; Boolean variables have no unit. "
        "<code>der(...)</code> variables are the state derivatives (Model Exchange).</p>",
        "</body></html>",
        "",
    ]
    return "\n".join(parts)
