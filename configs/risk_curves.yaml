# Hand-set risk curves of the paper's six elements (risk.curves.LogisticCurve):
#   r(x) = r_min + (r_max - r_min) * sigmoid((x - midpoint) / width)
# width < 0: risk falls as the feature grows. Units: distance/action_length/tether_length [m],
# visibility [0..1], turn [rad], tether_contacts [count]. These equal the embedded
# defaults (risk.curves.DEFAULT_CURVES); edit this file to override them.
distance:        {r_min: 0.005, r_max: 0.30, midpoint: 0.6,  width: -0.15}
visibility:      {r_min: 0.005, r_max: 0.25, midpoint: 0.35, width: -0.08}
action_length:   {r_min: 0.0,   r_max: 0.12, midpoint: 1.2,  width: 0.35}
turn:            {r_min: 0.0,   r_max: 0.15, midpoint: 1.2,  width: 0.25}
tether_length:   {r_min: 0.005, r_max: 0.10, midpoint: 15.0, width: 4.0}
tether_contacts: {r_min: 0.0,   r_max: 0.40, midpoint: 1.0,  width: 0.25}
