"""dvsa_control"""
