"""dvsa_common: what every dvsa package shares (names, QoS, parameters, diagnostics, service calls).

Depends on no other dvsa package, so each of them can import it. ``names``, ``errors``,
``stamps`` and ``config`` are pure; ``qos``, ``rosutil``, ``diagnostics`` and ``service`` use rclpy.
"""
