# The reference pages behind README.md. `mkdocs build --strict` runs in `make test` (tests/test_docs.py):
# every page is in the nav, and every link resolves inside the site.
site_name: quadswarm
site_description: A MAVLink SITL swarm of LQR-flown quadrotors and a ground-station formation service
docs_dir: docs
site_dir: out/site          # out/ is git-ignored; the test builds into a temporary directory
theme:
  name: mkdocs
markdown_extensions:
  - tables
  - toc:
      permalink: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Overview: index.md
  - Commands: commands.md
  - The agent's autopilot: autopilot.md
  - The flight core: flight-core.md
  - Time and lockstep: time.md
  - Formation service: formation-service.md
  - Neighbour plane: neighbour-plane.md
  - Several hosts and TLS: multi-host.md
  - Containers: containers.md
  - Security: security.md
  - Bad input and the geofence: bad-input.md
  - Testing your ground station: testing.md
  - Measurements: measurements.md
  - Code layout: layout.md
