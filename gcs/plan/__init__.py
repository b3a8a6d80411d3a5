"""The plan room: the GCS's side of planning -- the mission plan, approved plan bundles, the files
and figures of a plan.
"""
