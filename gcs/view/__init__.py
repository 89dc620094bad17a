"""quadswarm.gcs.view: the swarm in a browser, live (`quadswarm gcs --view`) or replayed (`quadswarm view RUN.csv`).

    server      ViewServer: the page, its script and the frames over HTTP (server-sent events), on a thread
    frame_json  one frame of the page as JSON: from a pass of the service, or from a record CSV's rows
    observer    LiveView: the service-loop observer that builds a frame at the view's rate
    replay      `quadswarm view RUN.csv`
    static/     index.html and view.js: plain JS on canvas, served from the package (no build step, no network)
"""
