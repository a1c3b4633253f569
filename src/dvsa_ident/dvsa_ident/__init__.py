"""dvsa_ident: identification of the DVSA inertias and dampings from clamped ringdowns."""
