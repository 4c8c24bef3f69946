"""Settings the examples use with ``--quick``: 320×240 with the focal lengths halved (same view)."""

QUICK = {
    "camera.width": 320,
    "camera.height": 240,
    "camera.au": 250.0,
    "camera.av": 250.0,
    "assumed.au": 450.0,
    "assumed.av": 400.0,
}
