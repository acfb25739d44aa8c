#include "geometry/camera.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
