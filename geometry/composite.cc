#include "geometry/composite.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
