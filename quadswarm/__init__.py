"""quadswarm: a MAVLink SITL swarm of LQR-flown quadrotors and a formation service.

One namespace, three rooms and what they share:

- `quadswarm.sitl`: one simulated vehicle (physics, LQR, autopilot, MAVLink services, agent, spawn);
- `quadswarm.formation`: formation math on numpy arrays, no I/O;
- `quadswarm.gcs`: the formation service, which knows vehicles only through MAVLink;
- here: the `quadswarm` command (`cli`), the MAVLink dialect and ArduCopter modes (`dialect`) and
  lat/lon <-> NED conversions (`geodesy`), shared so that no room defines them twice.

The rooms live in the repository's top-level folders; the distribution maps them under this
package (see pyproject.toml), so nothing but `quadswarm` lands in a user's site-packages.
"""

__version__ = "0.1.0"
