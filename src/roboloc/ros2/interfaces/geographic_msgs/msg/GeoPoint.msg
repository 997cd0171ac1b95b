# A point on the WGS 84 ellipsoid: latitude and longitude in degrees (north and east positive),
# altitude in metres above the ellipsoid (NaN when unknown).
float64 latitude
float64 longitude
float64 altitude
