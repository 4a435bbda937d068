#include "terrafe/data/log_io.h"
#include "test_support.h"

#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <filesystem>
#include <limits>
#include <tuple>

#include "synthetic_log.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"

namespace terrafe::data {
namespace {

namespace fs = std::filesystem;

constexpr const char* kOdomHeader = "Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel\n";
constexpr const char* kCmdHeader = "Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z\n";
constexpr const char* kOdomRow = "0.1,0.1,1,2,0.5,1.0,0.0,0.1\n";
constexpr const char* kCmdRow = "0.05,1,0,0,0,0,0.2\n";

class LogIoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = terrafe::testing::TempRoot() /
           ("terrafe_log_io_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  void WriteRun(const std::string& odom, const std::string& cmd, const std::string* triggers = nullptr) {
    WriteFileAtomically(dir_ / "odom.csv", odom);
    WriteFileAtomically(dir_ / "cmd_vel.csv", cmd);
    if (triggers != nullptr) WriteFileAtomically(dir_ / "triggers.csv", *triggers);
  }

  fs::path dir_;
};

bool BitEqual(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

void ExpectBitExact(const DrivingLog& a, const DrivingLog& b) {
  ASSERT_EQ(a.odom.size(), b.odom.size());
  ASSERT_EQ(a.commands.size(), b.commands.size());
  ASSERT_EQ(a.triggers.size(), b.triggers.size());
  for (std::size_t i = 0; i < a.odom.size(); ++i) {
    const OdomSample& p = a.odom[i];
    const OdomSample& q = b.odom[i];
    ASSERT_TRUE(BitEqual(p.record_time, q.record_time) && BitEqual(p.stamp, q.stamp) && BitEqual(p.x, q.x) &&
                BitEqual(p.y, q.y) && BitEqual(p.yaw, q.yaw) && BitEqual(p.vx, q.vx) && BitEqual(p.vy, q.vy) &&
                BitEqual(p.wz, q.wz))
        << "odometry row " << i;
  }
  for (std::size_t i = 0; i < a.commands.size(); ++i) {
    const CommandSample& p = a.commands[i];
    const CommandSample& q = b.commands[i];
    ASSERT_TRUE(BitEqual(p.time, q.time) && BitEqual(p.linear_x, q.linear_x) && BitEqual(p.linear_y, q.linear_y) &&
                BitEqual(p.linear_z, q.linear_z) && BitEqual(p.angular_x, q.angular_x) &&
                BitEqual(p.angular_y, q.angular_y) && BitEqual(p.angular_z, q.angular_z))
        << "command row " << i;
  }
  for (std::size_t i = 0; i < a.triggers.size(); ++i) {
    EXPECT_TRUE(BitEqual(a.triggers[i].time, b.triggers[i].time));
    EXPECT_EQ(a.triggers[i].scene, b.triggers[i].scene);
  }
}

TEST_F(LogIoTest, WriteReadRoundTripIsBitExact) {
  DrivingLog log = testing::MakeSyntheticLog({.duration_s = 2.0});
  // Awkward doubles: negative zero, subnormals, extremes, values without short decimal forms.
  const double awkward[] = {-0.0,
                            std::numeric_limits<double>::denorm_min(),
                            std::numeric_limits<double>::min(),
                            std::numeric_limits<double>::max(),
                            -std::numeric_limits<double>::max(),
                            0.1 + 0.2,
                            1.0 / 3.0,
                            std::nextafter(1.0, 2.0),
                            -123456789.123456789e-200};
  for (std::size_t k = 0; k < std::size(awkward); ++k) {
    log.odom[k].x = awkward[k];
    log.odom[k].vy = -awkward[k];
    log.commands[k].linear_y = awkward[k];
    log.commands[k].angular_x = awkward[std::size(awkward) - 1 - k];
  }
  log.triggers = {{0.5, "scene_0"}, {1.0 / 7.0, "scene_1"}};
  WriteDrivingLog(dir_, log);
  LoadReport report;
  // Extreme commands are implausible (CommandLimits) but must still round-trip when allowed.
  const CommandLimits unbounded{std::numeric_limits<double>::max(), std::numeric_limits<double>::max()};
  const DrivingLog back = ReadDrivingLog(dir_, &report, unbounded);
  ExpectBitExact(log, back);
  EXPECT_EQ(back.name, dir_.filename().string());
  EXPECT_TRUE(report.has_triggers);
  EXPECT_EQ(report.odom_rows, log.odom.size());
  EXPECT_EQ(report.command_rows, log.commands.size());
  EXPECT_EQ(report.trigger_rows, 2u);

  // Writing the same log again gives the same bytes.
  const std::string odom_bytes = ReadFile(dir_ / "odom.csv");
  WriteDrivingLog(dir_, back);
  EXPECT_EQ(ReadFile(dir_ / "odom.csv"), odom_bytes);
}

TEST_F(LogIoTest, RealLogRoundTripIsBitExact) {
  const fs::path real = testing::SharedDataDir() / "phoenix-warthog" / "pavement-ice-switching";
  if (!fs::exists(real / "odom.csv")) GTEST_SKIP() << "real logs not found at " << real;
  const DrivingLog log = ReadDrivingLog(real);
  WriteDrivingLog(dir_, log);
  ExpectBitExact(log, ReadDrivingLog(dir_));
}

TEST_F(LogIoTest, TriggersFileOnlyWhenThereAreTriggers) {
  DrivingLog log = testing::MakeSyntheticLog({.duration_s = 1.0});
  log.triggers = {{0.5, "scene3"}};
  WriteDrivingLog(dir_, log);
  EXPECT_TRUE(fs::exists(dir_ / "triggers.csv"));
  log.triggers.clear();
  WriteDrivingLog(dir_, log);  // a stale triggers.csv would change what is read back
  EXPECT_FALSE(fs::exists(dir_ / "triggers.csv"));
  EXPECT_TRUE(ReadDrivingLog(dir_).triggers.empty());
}

TEST_F(LogIoTest, AcceptsBomCrlfTrailingBlankLinesExtraAndReorderedColumns) {
  WriteRun(std::string("\xEF\xBB\xBF") + "yaw,extra,Time,time,xPos,yPos,xVel,yVel,zAngVel\r\n" +
               "0.5,foo,0.1,0.2,1,2,1.0,0.0,+0.1\r\n" + "-0.5,bar,0.3,0.4,1.5,2.5,1.5,0.25,-1e-3\r\n\r\n\n",
           std::string(kCmdHeader) + kCmdRow + "\n");
  const DrivingLog log = ReadDrivingLog(dir_);
  ASSERT_EQ(log.odom.size(), 2u);
  EXPECT_EQ(log.odom[0].record_time, 0.1);
  EXPECT_EQ(log.odom[0].stamp, 0.2);
  EXPECT_EQ(log.odom[0].yaw, 0.5);
  EXPECT_EQ(log.odom[0].wz, 0.1);
  EXPECT_EQ(log.odom[1].yaw, -0.5);
  EXPECT_EQ(log.odom[1].vy, 0.25);
  EXPECT_EQ(log.odom[1].wz, -1e-3);
  ASSERT_EQ(log.commands.size(), 1u);
  EXPECT_EQ(log.commands[0].angular_z, 0.2);
}

struct MalformedCase {
  std::string name;
  std::string odom;   // odom.csv content
  std::string cmd;    // cmd_vel.csv content
  std::string file;   // file the error must name
  std::string line;   // ":<line>" the error must contain
  std::string field;  // field the error must name
};

// Printed as its name, so test listings (and ctest names) stay short.
void PrintTo(const MalformedCase& c, std::ostream* os) { *os << c.name; }

class MalformedInputTest : public LogIoTest, public ::testing::WithParamInterface<MalformedCase> {};

TEST_P(MalformedInputTest, ThrowsInputErrorNamingFileLineAndField) {
  const MalformedCase& c = GetParam();
  WriteRun(c.odom, c.cmd);
  try {
    ReadDrivingLog(dir_);
    FAIL() << "no error for " << c.name;
  } catch (const InputError& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find((dir_ / c.file).string()), std::string::npos) << message;
    EXPECT_NE(message.find(c.line + ":"), std::string::npos) << message;
    EXPECT_NE(message.find("field '" + c.field + "'"), std::string::npos) << message;
    EXPECT_EQ(e.field(), c.field);
    EXPECT_EQ(":" + std::to_string(e.line()), c.line);
  }
}

const std::string kGoodOdom = std::string(kOdomHeader) + kOdomRow + "0.2,0.2,1.1,2,0.5,1.0,0.0,0.1\n";
const std::string kGoodCmd = std::string(kCmdHeader) + kCmdRow;

INSTANTIATE_TEST_SUITE_P(
    LogIo, MalformedInputTest,
    ::testing::Values(
        MalformedCase{"non_numeric", kGoodOdom + "0.3,0.3,1.2,2,0.5,abc,0.0,0.1\n", kGoodCmd, "odom.csv", ":4",
                      "xVel"},
        MalformedCase{"nan", std::string(kOdomHeader) + "0.1,0.1,1,2,nan,1.0,0.0,0.1\n", kGoodCmd, "odom.csv", ":2",
                      "yaw"},
        MalformedCase{"inf", kGoodOdom + "0.3,0.3,1.2,-inf,0.5,1,0.0,0.1\n", kGoodCmd, "odom.csv", ":4", "yPos"},
        MalformedCase{"out_of_range", kGoodOdom + "0.3,0.3,1e999,2,0.5,1,0.0,0.1\n", kGoodCmd, "odom.csv", ":4",
                      "xPos"},
        MalformedCase{"empty_field", kGoodOdom + "0.3,,1.2,2,0.5,1,0.0,0.1\n", kGoodCmd, "odom.csv", ":4", "time"},
        MalformedCase{"trailing_garbage", kGoodOdom + "0.3,0.3,1.2,2,0.5,1,0.0,0.1x\n", kGoodCmd, "odom.csv", ":4",
                      "zAngVel"},
        MalformedCase{"too_few_columns", kGoodOdom + "0.3,0.3,1.2,2,0.5,1,0.0\n", kGoodCmd, "odom.csv", ":4",
                      "zAngVel"},
        MalformedCase{"too_many_columns", kGoodOdom + "0.3,0.3,1.2,2,0.5,1,0.0,0.1,7\n", kGoodCmd, "odom.csv", ":4",
                      "column 9 (extra)"},
        MalformedCase{"missing_column", "Time,time,xPos,yPos,yaw,xVel,zAngVel\n0,0,0,0,0,0,0\n", kGoodCmd,
                      "odom.csv", ":1", "yVel"},
        MalformedCase{"empty_file", "", kGoodCmd, "odom.csv", ":1", "header"},
        MalformedCase{"command_non_numeric", kGoodOdom, kGoodCmd + "0.1,1,0,0,0,0,fast\n", "cmd_vel.csv", ":3",
                      "angular.z"},
        MalformedCase{"command_missing_column", kGoodOdom, "Time,linear.x,angular.z\n0,1,2\n", "cmd_vel.csv", ":1",
                      "linear.y"}),
    [](const ::testing::TestParamInfo<MalformedCase>& info) { return info.param.name; });

TEST_F(LogIoTest, HeaderWithoutRowsIsAnError) {
  WriteRun(kOdomHeader, kGoodCmd);
  try {
    ReadDrivingLog(dir_);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("odom.csv:2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("no data rows"), std::string::npos) << e.what();
  }
}

TEST_F(LogIoTest, BlankLineInsideDataIsAnError) {
  WriteRun(std::string(kOdomHeader) + kOdomRow + "\n" + kOdomRow, kGoodCmd);
  try {
    ReadDrivingLog(dir_);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_EQ(e.line(), 3u) << e.what();
  }
}

TEST_F(LogIoTest, HeaderOnlyTriggersMeansNoTriggers) {
  const std::string triggers = "Time,Scene\r\n";
  WriteRun(kGoodOdom, kGoodCmd, &triggers);
  LoadReport report;
  EXPECT_TRUE(ReadDrivingLog(dir_ / ".", &report).triggers.empty());
  EXPECT_TRUE(report.has_triggers);
  EXPECT_EQ(ReadDrivingLog(dir_ / "").name, dir_.filename().string());
  EXPECT_EQ(ReadDrivingLog(dir_ / ".").name, dir_.filename().string());
}

TEST_F(LogIoTest, BadTriggersAreErrors) {
  const std::string triggers = "Time,Scene\n1.0,scene_1\n2.0,\n";
  WriteRun(kGoodOdom, kGoodCmd, &triggers);
  try {
    ReadDrivingLog(dir_);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("triggers.csv:3: field 'Scene'"), std::string::npos) << e.what();
  }
}

TEST_F(LogIoTest, MissingFileNamesThePath) {
  WriteFileAtomically(dir_ / "odom.csv", kGoodOdom);
  try {
    ReadDrivingLog(dir_);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find((dir_ / "cmd_vel.csv").string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("missing"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ReadDrivingLog(dir_ / "no_such_run"), InputError);
  EXPECT_THROW(ReadDrivingLog(dir_ / "odom.csv"), InputError);  // not a directory
}

TEST_F(LogIoTest, FailingWriteLeavesExistingFilesIntact) {
  const DrivingLog good = testing::MakeSyntheticLog({.duration_s = 1.0});
  WriteDrivingLog(dir_, good);
  const std::string odom_before = ReadFile(dir_ / "odom.csv");
  const std::string cmd_before = ReadFile(dir_ / "cmd_vel.csv");

  // Unwritable content: fails before any file is touched.
  DrivingLog bad = testing::MakeSyntheticLog({.duration_s = 2.0});
  bad.commands.back().angular_z = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(WriteDrivingLog(dir_, bad), Error);
  EXPECT_EQ(ReadFile(dir_ / "odom.csv"), odom_before);
  EXPECT_EQ(ReadFile(dir_ / "cmd_vel.csv"), cmd_before);
  bad = testing::MakeSyntheticLog({.duration_s = 2.0});
  bad.triggers = {{1.0, "scene,1"}};
  EXPECT_THROW(WriteDrivingLog(dir_, bad), Error);
  EXPECT_EQ(ReadFile(dir_ / "odom.csv"), odom_before);

  // A failure while writing (cmd_vel.csv cannot be replaced: it is a non-empty directory):
  // every file is either its old or its new complete content, and no temporary remains.
  fs::remove(dir_ / "cmd_vel.csv");
  fs::create_directories(dir_ / "cmd_vel.csv" / "blocker");
  const DrivingLog other = testing::MakeSyntheticLog({.duration_s = 3.0});
  EXPECT_THROW(WriteDrivingLog(dir_, other), IoError);
  EXPECT_EQ(ReadFile(dir_ / "odom.csv"), FormatOdomCsv(other.odom));
  for (const auto& entry : fs::directory_iterator(dir_)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos) << entry.path();
  }
}

// A 2 MB "line" (a sparse or binary file) is refused when it passes 1 MiB, naming file and
// line, instead of being held whole (and, at gigabytes, ending in std::bad_alloc).
TEST_F(LogIoTest, OverlongLineIsRefusedNamingFileAndLine) {
  WriteFileAtomically(dir_ / "cmd_vel.csv", std::string(kCmdHeader) + kCmdRow);
  WriteFileAtomically(dir_ / "odom.csv", std::string(kOdomHeader) + kOdomRow + std::string(2'000'000, '\0'));
  try {
    ReadDrivingLog(dir_);
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), (dir_ / "odom.csv").string());
    EXPECT_EQ(e.line(), 3u);
    EXPECT_NE(std::string(e.what()).find("line longer than 1048576 bytes"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace terrafe::data
