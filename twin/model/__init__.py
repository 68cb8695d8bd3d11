"""The domain model: what the planners, the executor and the emulator agree the world is.

* :mod:`~.scenario`: every physical parameter (Table I defaults), loaded and checked;
* :mod:`~.physics`: the one energy model (Eq. 2-5: rotor power, transit, hover, harvest);
* :mod:`~.solar`: the sun at the site (pvlib, or the paper's hourly profile);
* :mod:`~.radio`: the two-stage SINR / OFDMA association of P2;
* :mod:`~.evaluate`: the P3 objective and its constraints, the one scorer of every plan;
* :mod:`~.mapping`: P2's served users per hour and per number of serving UAVs, with waypoints;
* :mod:`~.forecast`: the rest of a day from a measured state (deviation watch, re-planning);
* :mod:`~.energy`: a vehicle's battery as the model integrates it;
* :mod:`~.geo`, :mod:`~.io`, :mod:`~.errors`: site coordinates, atomic files, the one-line error.

It imports nothing of :mod:`uav_twin.twin.emulator`, the missions or the policies.
"""
