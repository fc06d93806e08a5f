"""Camera intrinsics, camera→base hand–eye, base→task frame, flange→tool tip pivot: files, fitting, validity."""
