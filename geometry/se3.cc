#include "geometry/se3.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
