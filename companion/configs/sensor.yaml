# Downward camera model (companion.core.sensor.SensorConfig). At ref_altitude_m with 1 m cells this is
# the paper's 2-D setting exactly: a 5 x 5 footprint, error 0.01 + 0.1 * Chebyshev distance.
ref_altitude_m: 10.0            # m above ground where the values below hold
ref_half_width_m: 2.5           # half side of the square ground footprint at ref altitude (m)
footprint_scales_with_altitude: true   # fixed field of view: w(h) = ref_half_width_m * h / ref_altitude_m
centre_error: 0.01              # error rate at the footprint centre, ref altitude
error_per_m_from_centre: 0.1    # + per metre from the centre at ref altitude (x ref_altitude_m / h)
error_per_m_altitude: 0.004     # + per metre of altitude above ref_altitude_m
distance_metric: chebyshev      # or euclidean
min_error_rate: 0.001
max_error_rate: 0.45
min_altitude_m: 2.0
max_altitude_m: 60.0
