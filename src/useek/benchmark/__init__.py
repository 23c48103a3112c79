"""Long measurements behind ``useek benchmark``: they train what is missing, evaluate and report."""
