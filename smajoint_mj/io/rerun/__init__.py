"""Visual logging with rerun: the layout, the MJCF scene and the sink a run feeds."""
