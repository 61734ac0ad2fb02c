// Long tracking runs (label slow): the whole noisy synthetic loop and the 300
// frames of 7scenes-300 at 10 mm, each started from its first pose and compared
// with the reference poses without alignment (bounds: tracking_util.h).

#include "tracking_util.h"

namespace slamcast::fusion {
namespace {

TEST(SlowTracking, KeepsTheTrajectoryOnTheWholeNoisySyntheticLoop) { test::track_synthetic(120); }

#if SLAMCAST_TEST_READERS
TEST(SlowTracking, FollowsTheProvidedPosesOnSevenScenesAt10mm) { test::track_seven_scenes(0.01f, 300); }
#endif

}  // namespace
}  // namespace slamcast::fusion
