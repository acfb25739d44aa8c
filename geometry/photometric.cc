#include "geometry/photometric.h"

namespace rdvo::geometry {}  // namespace rdvo::geometry
