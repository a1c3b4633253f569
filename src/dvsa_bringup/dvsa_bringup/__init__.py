"""dvsa_bringup"""
