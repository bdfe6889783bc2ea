// MDv (the 2014 report's voting, faithful) and MDv+ (ours) on synthetic estimate vectors, plus
// one real-frame refinement of MDv+ on the milk frame.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "fusion/fusion.hpp"
#include "mdreg/error.hpp"
#include "mdreg/geometry.hpp"
#include "mdreg/noise.hpp"
#include "mdreg/pcd_io.hpp"
#include "test_data.hpp"

namespace mdreg::eval {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr std::size_t kInliers = 50;
constexpr double kSpread2dPx = 150;  // median inlier spread of SIFT in the proxy
constexpr double kSpread3dM = 0.3;

// An ok estimate of `id` at angle_deg whose residual, spread and inliers predict sigma_deg
// (sigma = residual / (spread sqrt(n)) rad).
Estimate Vote(int id, double angle_deg, double sigma_deg = 0.05, std::size_t inliers = kInliers) {
  Estimate e;
  e.measure_id = id;
  e.ok = true;
  e.rotation_deg = angle_deg;
  e.correspondences = 2 * inliers;
  e.inliers = inliers;
  e.inlier_rate = 0.5;
  const bool is_2d = MeasureModality(id) == Modality::k2D;
  e.inlier_spread = is_2d ? kSpread2dPx : kSpread3dM;
  e.residual_rms = sigma_deg * kPi / 180.0 * e.inlier_spread * std::sqrt(double(inliers));
  if (is_2d) {
    e.H_sample_from_a = HomographyFromRotation(Intrinsics{}, angle_deg);
  } else {
    e.T_sample_from_a = RotationAboutOpticalAxis(angle_deg);
  }
  return e;
}

Estimate Failed(int id, const std::string& reason = "no correspondences") {
  Estimate e;
  e.measure_id = id;
  e.reason = reason;
  return e;
}

MdvPlusOptions NoRefine() {
  MdvPlusOptions o;
  o.refine = false;
  return o;
}

FusionResult Plus(const std::vector<Estimate>& estimates, const MdvPlusOptions& o = NoRefine()) {
  return MdvPlus(estimates, Frame{}, Frame{}, o);
}

// MDv+'s record of the vote of measure `id`.
const Json& VoteJson(const FusionResult& r, int id) {
  for (const Json& v : r.estimate.details.at("votes")) {
    if (v.at("measure_id").get<int>() == id) return v;
  }
  static const Json none;
  ADD_FAILURE() << "no vote of " << MeasureName(id);
  return none;
}

// ---------------------------------------------------------------------------------------------
// Measure names.

TEST(Measures, NamesRoundTripAndModalities) {
  const std::vector<std::string> names = {"SIFT",     "SURF",  "ORB",   "BRISK",  "FPFH", "SHOT352",
                                          "SHOT1344", "MD2dR", "MD3dR", "MD3dUR", "MDv",  "MDv+"};
  ASSERT_EQ(names.size(), std::size_t(kMeasureCount));
  for (int id = 0; id < kMeasureCount; ++id) {
    EXPECT_EQ(MeasureName(id), names[id]);
    EXPECT_EQ(MeasureFromName(names[id]), id);
  }
  EXPECT_EQ(MeasureFromName("mdv+"), kMdvPlus);
  EXPECT_EQ(MeasureFromName("shot1344"), kShot1344);
  EXPECT_EQ(MeasureFromName("SHOT"), -1);
  EXPECT_EQ(MeasureFromName(""), -1);
  EXPECT_STREQ(MeasureName(12), "unknown");
  for (int id : {kSift, kSurf, kOrb, kBrisk, kMd2dR}) EXPECT_EQ(MeasureModality(id), Modality::k2D);
  for (int id : {kFpfh, kShot352, kShot1344, kMd3dR, kMd3dUR}) EXPECT_EQ(MeasureModality(id), Modality::k3D);
  EXPECT_EQ(MeasureModality(kMdv), Modality::kFused);
  EXPECT_EQ(MeasureModality(kMdvPlus), Modality::kFused);
  EXPECT_THROW(MeasureModality(-1), Error);
  EXPECT_THROW(MeasureModality(kMeasureCount), Error);
}

// ---------------------------------------------------------------------------------------------
// MDv.

TEST(Mdv, FirstVoteAnchorsItsCluster) {
  // ORB is 0.16 from SURF but 0.35 from SIFT, the cluster's first vote: it starts its own.
  const FusionResult r =
      MultiDescriptorVote({Vote(kSift, 20.0), Vote(kSurf, 20.19), Vote(kOrb, 20.35), Vote(kFpfh, 20.1)}, {});
  ASSERT_EQ(r.clusters.size(), 2u);
  EXPECT_EQ(r.clusters[0].members, (std::vector<int>{kSift, kSurf, kFpfh}));
  EXPECT_EQ(r.clusters[1].members, (std::vector<int>{kOrb}));
  EXPECT_DOUBLE_EQ(r.clusters[0].first_deg, 20.0);
  EXPECT_EQ(r.winner, 0);
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  EXPECT_EQ(r.estimate.measure_id, kMdv);
  EXPECT_NEAR(r.estimate.rotation_deg, (20.0 + 20.19 + 20.1) / 3, 1e-12);
  EXPECT_NEAR(AngleFromRigidDeg(r.estimate.T_sample_from_a), r.estimate.rotation_deg, 1e-9);
  EXPECT_EQ(r.estimate.correspondences, 4u);
  EXPECT_EQ(r.estimate.inliers, 3u);
  ASSERT_EQ(r.clusters[0].weights.size(), 3u);
  EXPECT_DOUBLE_EQ(r.clusters[0].weights[0], 1.0 / 3);
  EXPECT_EQ(r.estimate.details["clusters"].size(), 2u);
}

TEST(Mdv, ThresholdDecidesMembership) {
  const std::vector<Estimate> in = {Vote(kSift, 10.0), Vote(kSurf, 10.19), Vote(kOrb, 10.21), Vote(kFpfh, 10.0)};
  const FusionResult r = MultiDescriptorVote(in, {});
  ASSERT_EQ(r.clusters.size(), 2u);
  EXPECT_EQ(r.clusters[0].members, (std::vector<int>{kSift, kSurf, kFpfh}));
  VoteOptions wide;
  wide.vote_threshold_deg = 0.3;
  const FusionResult w = MultiDescriptorVote(in, wide);
  ASSERT_EQ(w.clusters.size(), 1u);
  EXPECT_NEAR(w.estimate.rotation_deg, (10.0 + 10.19 + 10.21 + 10.0) / 4, 1e-12);
}

TEST(Mdv, WrapsAroundPlusMinus180) {
  // 179.95 and -179.9 are 0.15 apart across the cut; their mean is 180.025 = -179.975.
  const FusionResult r = MultiDescriptorVote({Vote(kSift, 179.95), Vote(kFpfh, -179.9)}, {});
  ASSERT_EQ(r.clusters.size(), 1u);
  ASSERT_TRUE(r.estimate.ok);
  EXPECT_NEAR(r.estimate.rotation_deg, -179.975, 1e-9);
  EXPECT_NEAR(r.clusters[0].spread_deg, 0.075, 1e-9);
}

TEST(Mdv, WinnerMustHoldBothModalities) {
  // Four 2D votes agree at 10.0; the only mixed cluster is smaller and wins.
  const FusionResult r = MultiDescriptorVote({Vote(kSift, 10.0), Vote(kSurf, 10.0), Vote(kOrb, 10.0),
                                              Vote(kBrisk, 10.01), Vote(kMd2dR, 10.5), Vote(kFpfh, 10.55)},
                                             {});
  ASSERT_EQ(r.clusters.size(), 2u);
  EXPECT_EQ(r.winner, 1);
  EXPECT_FALSE(r.clusters[0].has_3d);
  ASSERT_TRUE(r.estimate.ok);
  EXPECT_NEAR(r.estimate.rotation_deg, 10.525, 1e-12);
  // Both modalities voted but no cluster holds both: failed, with the reason.
  const FusionResult apart = MultiDescriptorVote({Vote(kSift, 10.0), Vote(kSurf, 10.0), Vote(kFpfh, 12.0)}, {});
  EXPECT_FALSE(apart.estimate.ok);
  EXPECT_EQ(apart.winner, -1);
  EXPECT_NE(apart.estimate.reason.find("both 2D and 3D"), std::string::npos);
  EXPECT_TRUE(std::isnan(apart.estimate.rotation_deg));
}

TEST(Mdv, OneModalityMissingEntirelyFallsBackToTheLargestCluster) {
  // No valid depth: only 2D votes exist, so the both-modalities rule cannot apply.
  const FusionResult only_2d =
      MultiDescriptorVote({Vote(kSift, 10.0), Vote(kSurf, 10.1), Vote(kOrb, 11.0), Vote(kMd2dR, 10.05)}, {});
  ASSERT_TRUE(only_2d.estimate.ok) << only_2d.estimate.reason;
  EXPECT_EQ(only_2d.winner, 0);
  EXPECT_NEAR(only_2d.estimate.rotation_deg, (10.0 + 10.1 + 10.05) / 3, 1e-12);
  EXPECT_FALSE(only_2d.estimate.details["both_modalities_required"].get<bool>());
  // No texture: only 3D votes.
  const FusionResult only_3d = MultiDescriptorVote({Vote(kFpfh, -5.0), Vote(kShot352, -5.1)}, {});
  ASSERT_TRUE(only_3d.estimate.ok);
  EXPECT_NEAR(only_3d.estimate.rotation_deg, -5.05, 1e-12);
}

TEST(Mdv, TiesGoToTheLowerSpread) {
  // Two mixed clusters of two votes: spread 0.075 at 5 deg, 0.01 at 6 deg.
  const FusionResult r =
      MultiDescriptorVote({Vote(kSift, 5.0), Vote(kSurf, 6.0), Vote(kFpfh, 5.15), Vote(kShot352, 6.02)}, {});
  ASSERT_EQ(r.clusters.size(), 2u);
  EXPECT_NEAR(r.clusters[0].spread_deg, 0.075, 1e-12);
  EXPECT_NEAR(r.clusters[1].spread_deg, 0.01, 1e-12);
  EXPECT_EQ(r.winner, 1);
  EXPECT_NEAR(r.estimate.rotation_deg, 6.01, 1e-12);
  // Larger beats tighter.
  const FusionResult s = MultiDescriptorVote(
      {Vote(kSift, 5.0), Vote(kSurf, 6.0), Vote(kFpfh, 5.15), Vote(kShot352, 6.02), Vote(kMd3dR, 5.1)}, {});
  EXPECT_EQ(s.winner, 0);
}

TEST(Mdv, AllFailedIsFailed) {
  const FusionResult r = MultiDescriptorVote({Failed(kSift), Failed(kFpfh), Failed(kMd3dR, "too few points")}, {});
  EXPECT_FALSE(r.estimate.ok);
  EXPECT_EQ(r.winner, -1);
  EXPECT_TRUE(r.clusters.empty());
  EXPECT_NE(r.estimate.reason.find("no estimate voted"), std::string::npos);
  EXPECT_EQ(r.estimate.correspondences, 0u);
  EXPECT_FALSE(MultiDescriptorVote({}, {}).estimate.ok);
  const Json j = r.ToJson();  // NaN rotation and all: serialisable, with the reason
  EXPECT_EQ(j["measure"], "MDv");
  EXPECT_FALSE(j["ok"].get<bool>());
  EXPECT_NO_THROW(j.dump());
}

TEST(Mdv, OnlyOkEstimatesWithEnoughInliersVote) {
  Estimate failed_with_angle = Vote(kOrb, 40.0);
  failed_with_angle.ok = false;
  failed_with_angle.reason = "degenerate";
  Estimate fused = Vote(kSift, 40.0);
  fused.measure_id = kMdv;
  const FusionResult r =
      MultiDescriptorVote({Vote(kSift, 30.0, 0.05, 3), Vote(kSurf, 30.0, 0.05, 4), Vote(kFpfh, 30.1, 0.05, 4),
                           failed_with_angle, fused, Vote(kShot352, 40.0, 0.05, 3)},
                          {});
  ASSERT_EQ(r.clusters.size(), 1u);
  EXPECT_EQ(r.clusters[0].members, (std::vector<int>{kSurf, kFpfh}));
  EXPECT_EQ(r.estimate.correspondences, 2u);
  EXPECT_NEAR(r.estimate.rotation_deg, 30.05, 1e-12);
  EXPECT_EQ(r.estimate.details["votes"].size(), 6u);
  EXPECT_FALSE(r.estimate.details["votes"][0]["votes"].get<bool>());
  // min_inliers is an option.
  VoteOptions three;
  three.min_inliers = 3;
  EXPECT_EQ(
      MultiDescriptorVote({Vote(kSift, 30.0, 0.05, 3), Vote(kFpfh, 30.0, 0.05, 3)}, three).estimate.correspondences,
      2u);
  Estimate bad_id = Vote(kSift, 1.0);
  bad_id.measure_id = -1;
  EXPECT_THROW(MultiDescriptorVote({bad_id}, {}), Error);
}

TEST(Mdv, VotesInIdOrderSoInputOrderDoesNotMatterButLabelsDo) {
  std::vector<Estimate> in = {Vote(kSift, 20.0), Vote(kSurf, 20.19), Vote(kOrb, 20.35), Vote(kFpfh, 20.3)};
  const double reference = MultiDescriptorVote(in, {}).estimate.rotation_deg;
  std::mt19937 rng(7);
  for (int k = 0; k < 20; ++k) {
    std::shuffle(in.begin(), in.end(), rng);
    EXPECT_EQ(MultiDescriptorVote(in, {}).estimate.rotation_deg, reference);
  }
  // The same four angles with SIFT and ORB swapped: a different first vote, a different answer
  // (the report's order dependence, kept on purpose).
  const double swapped =
      MultiDescriptorVote({Vote(kSift, 20.35), Vote(kSurf, 20.19), Vote(kOrb, 20.0), Vote(kFpfh, 20.3)}, {})
          .estimate.rotation_deg;
  EXPECT_GT(std::abs(swapped - reference), 0.03);  // 20.325 vs 20.28
}

TEST(Mdv, OptionsCheckNamesTheField) {
  VoteOptions o;
  o.vote_threshold_deg = 0;
  try {
    o.Check();
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("vote_threshold_deg"), std::string::npos);
  }
  EXPECT_THROW(MultiDescriptorVote({}, o), Error);
  EXPECT_EQ(VoteOptions{}.ToJson()["vote_threshold_deg"].get<double>(), 0.2);
}

// ---------------------------------------------------------------------------------------------
// MDv+ on synthetic votes (no refinement).

// The proxy's worst MDv case (grabber, 60 deg, as signed errors): four 2D-ish votes biased by
// -0.15..-0.27, an unrefined 3D vote at -0.077 and the precise vote at +0.012.
std::vector<Estimate> WorstProxyCase() {
  return {Vote(kSift, 60 - 0.192, 0.04), Vote(kSurf, 60 - 0.155, 0.04), Vote(kOrb, 60 - 0.269, 0.1),
          Vote(kFpfh, 60 + 0.012, 0.003), Vote(kMd3dR, 60 - 0.077, 0.2)};
}

TEST(MdvPlus, SameAnswerForAnyVoteOrder) {
  std::vector<Estimate> in = WorstProxyCase();
  in.push_back(Vote(kBrisk, 60.9, 0.05));   // an outlier
  in.push_back(Vote(kShot352, 59.2, 0.3));  // another
  in.push_back(Vote(kMd2dR, 60 - 0.1, 0.03));
  in.push_back(Failed(kShot1344));
  const FusionResult reference = Plus(in);
  ASSERT_TRUE(reference.estimate.ok) << reference.estimate.reason;
  std::mt19937 rng(11);
  for (int k = 0; k < 200; ++k) {
    std::shuffle(in.begin(), in.end(), rng);
    const FusionResult r = Plus(in);
    ASSERT_EQ(r.estimate.rotation_deg, reference.estimate.rotation_deg) << "shuffle " << k;
    ASSERT_EQ(r.clusters[r.winner].members, reference.clusters[reference.winner].members);
    ASSERT_EQ(r.clusters[r.winner].weights, reference.clusters[reference.winner].weights);
  }
}

TEST(MdvPlus, RelabellingTheVotesDoesNotChangeIt) {
  // The MDv label test above, through MDv+: swapping which 2D measure carries which angle
  // changes MDv by 0.045 deg and MDv+ not at all.
  const std::vector<Estimate> a = {Vote(kSift, 20.0), Vote(kSurf, 20.19), Vote(kOrb, 20.35), Vote(kFpfh, 20.3)};
  const std::vector<Estimate> b = {Vote(kSift, 20.35), Vote(kSurf, 20.19), Vote(kOrb, 20.0), Vote(kFpfh, 20.3)};
  EXPECT_GT(
      std::abs(MultiDescriptorVote(a, {}).estimate.rotation_deg - MultiDescriptorVote(b, {}).estimate.rotation_deg),
      0.03);
  EXPECT_EQ(Plus(a).estimate.rotation_deg, Plus(b).estimate.rotation_deg);
}

TEST(MdvPlus, FixesTheAnchoringWorstCase) {
  const std::vector<Estimate> in = WorstProxyCase();
  const FusionResult mdv = MultiDescriptorVote(in, {});
  ASSERT_TRUE(mdv.estimate.ok);
  // MDv reproduces the proxy's -0.173: the precise vote is 0.204 from the anchor, left out.
  EXPECT_NEAR(mdv.estimate.rotation_deg - 60, -0.173, 0.001);
  const FusionResult plus = Plus(in);
  ASSERT_TRUE(plus.estimate.ok) << plus.estimate.reason;
  // Every vote is within its gate of the one mode; the precise vote dominates the weights.
  const VoteCluster& w = plus.clusters[plus.winner];
  EXPECT_EQ(w.members.size(), 5u);
  const double err = plus.estimate.rotation_deg - 60;
  std::printf("proxy worst case: MDv %+.4f, MDv+ %+.4f deg\n", mdv.estimate.rotation_deg - 60, err);
  EXPECT_LT(std::abs(err), 0.02) << plus.ToJson().dump(1);
  EXPECT_LT(std::abs(err), std::abs(mdv.estimate.rotation_deg - 60) / 5);
}

TEST(MdvPlus, DownWeightsANoisyVote) {
  // SIFT and FPFH agree at 30.0 (sigma 0.02); BRISK, 0.15 off, is noisy (sigma 0.3). MDv takes
  // the plain mean (30.05); MDv+ gives BRISK weight ~ (0.022/0.3)^2 / 2.
  const std::vector<Estimate> in = {Vote(kSift, 30.0, 0.02), Vote(kBrisk, 30.15, 0.3), Vote(kFpfh, 30.0, 0.02)};
  EXPECT_NEAR(MultiDescriptorVote(in, {}).estimate.rotation_deg, 30.05, 1e-12);
  const FusionResult r = Plus(in);
  ASSERT_TRUE(r.estimate.ok);
  const VoteCluster& w = r.clusters[r.winner];
  ASSERT_EQ(w.members, (std::vector<int>{kSift, kBrisk, kFpfh}));
  const double s_fine = std::hypot(0.02, 0.01), s_noisy = std::hypot(0.3, 0.01);  // with floor
  const double w_fine = 1 / (s_fine * s_fine), w_noisy = 1 / (s_noisy * s_noisy);
  EXPECT_NEAR(w.weights[1], w_noisy / (2 * w_fine + w_noisy), 1e-9);
  EXPECT_LT(w.weights[1], 0.005);
  EXPECT_NEAR(r.estimate.rotation_deg, 30.0 + 0.15 * w_noisy / (2 * w_fine + w_noisy), 1e-9);
  EXPECT_LT(r.estimate.rotation_deg - 30.0, 0.001);
  EXPECT_NEAR(r.estimate.details["fused_sigma_deg"].get<double>(), 1 / std::sqrt(2 * w_fine + w_noisy), 1e-9);
  // Without residuals a vote falls back to its modality's default sigma.
  Estimate blind = Vote(kBrisk, 30.15);
  blind.residual_rms = std::numeric_limits<double>::quiet_NaN();
  const FusionResult b = Plus({Vote(kSift, 30.0, 0.02), blind, Vote(kFpfh, 30.0, 0.02)});
  const Json& brisk = VoteJson(b, kBrisk);
  EXPECT_NEAR(brisk["sigma_deg"].get<double>(), std::hypot(0.1, 0.01), 1e-12);
  EXPECT_FALSE(brisk["sigma_from_fit"].get<bool>());
  EXPECT_TRUE(VoteJson(b, kSift)["sigma_from_fit"].get<bool>());
}

TEST(MdvPlus, RequiresBothModalitiesWhenBothVoted) {
  // A tight 2D-only mode at 10.0 (four votes) and a 2D+3D mode at 11.0.
  const std::vector<Estimate> in = {Vote(kSift, 10.0, 0.02),  Vote(kSurf, 10.0, 0.02),  Vote(kOrb, 10.01, 0.02),
                                    Vote(kBrisk, 10.0, 0.02), Vote(kMd2dR, 11.0, 0.05), Vote(kShot352, 11.05, 0.1)};
  const FusionResult r = Plus(in);
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  ASSERT_EQ(r.clusters.size(), 2u);
  EXPECT_GT(r.clusters[0].density, r.clusters[1].density);
  EXPECT_EQ(r.winner, 1);
  EXPECT_NEAR(r.estimate.rotation_deg, 11.0, 0.05);
  MdvPlusOptions any = NoRefine();
  any.require_both_modalities = false;
  EXPECT_NEAR(Plus(in, any).estimate.rotation_deg, 10.0, 0.01);
  // 2D and 3D both voted but never agree: failed, with the reason.
  const FusionResult apart = Plus({Vote(kSift, 10.0, 0.02), Vote(kFpfh, 12.0, 0.1)});
  EXPECT_FALSE(apart.estimate.ok);
  EXPECT_NE(apart.estimate.reason.find("both 2D and 3D"), std::string::npos);
  // Only one modality voted (no depth, say): its best mode is used.
  const FusionResult only_2d = Plus({Vote(kSift, 10.0, 0.02), Vote(kSurf, 10.02, 0.02)});
  ASSERT_TRUE(only_2d.estimate.ok);
  EXPECT_NEAR(only_2d.estimate.rotation_deg, 10.01, 1e-9);
  EXPECT_FALSE(only_2d.estimate.details["both_required"].get<bool>());
}

TEST(MdvPlus, FailedWhenNothingValid) {
  const FusionResult r = Plus({Failed(kSift), Vote(kFpfh, 3.0, 0.05, 3), Failed(kMd3dR)});
  EXPECT_FALSE(r.estimate.ok);
  EXPECT_NE(r.estimate.reason.find("no estimate voted"), std::string::npos);
  EXPECT_EQ(r.winner, -1);
  EXPECT_EQ(r.estimate.measure_id, kMdvPlus);
  EXPECT_FALSE(Plus({}).estimate.ok);
  EXPECT_EQ(r.ToJson()["measure"], "MDv+");
  EXPECT_NO_THROW(r.ToJson().dump());
  MdvPlusOptions bad = NoRefine();
  bad.gate_sigma = -1;
  EXPECT_THROW(Plus({}, bad), Error);
  bad = NoRefine();
  bad.sigma_floor_deg = 0;  // a zero-residual vote would take infinite weight
  EXPECT_THROW(bad.Check(), Error);
  bad = NoRefine();
  bad.icp.max_iterations = 0;
  try {
    bad.Check();
    FAIL() << "no throw";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("MdvPlusOptions.icp"), std::string::npos);
  }
}

TEST(MdvPlus, WrapsAroundPlusMinus180) {
  const FusionResult r = Plus({Vote(kSift, 179.98, 0.02), Vote(kFpfh, -179.98, 0.02)});
  ASSERT_TRUE(r.estimate.ok);
  EXPECT_NEAR(std::abs(r.estimate.rotation_deg), 180.0, 1e-9);
  EXPECT_EQ(r.clusters[r.winner].members.size(), 2u);
}

// Votes drawn from per-measure error models read off the proxy (mean abs error of the correct
// votes; share of votes outside MDv's winner as the outlier rate; 3D rates for SHOT and the
// merged 3D measures are guesses), with self-reported sigmas mis-calibrated by a log-normal
// factor (x/÷ 1.5). MDv+ (fused angle, no ICP) must beat MDv and the best single measure.
TEST(MdvPlus, BeatsMdvAndEveryMeasureOnSimulatedVotes) {
  struct Model {
    int id;
    double sigma_deg, outlier_rate;
  };
  const std::vector<Model> models = {
      {kSift, 0.03, 0.05},    {kSurf, 0.035, 0.06},   {kOrb, 0.08, 0.18},   {kBrisk, 0.06, 0.12}, {kFpfh, 0.15, 0.36},
      {kShot352, 0.12, 0.25}, {kShot1344, 0.08, 0.2}, {kMd2dR, 0.04, 0.07}, {kMd3dR, 0.1, 0.2},   {kMd3dUR, 0.2, 0.3}};
  std::mt19937 rng(2014);
  std::normal_distribution<double> normal(0, 1);
  std::uniform_real_distribution<double> unit(0, 1);
  const int trials = 2000;
  double mdv_sum = 0, plus_sum = 0, plus_uniform_sum = 0;
  std::vector<double> single_sum(models.size(), 0);
  int mdv_failed = 0, plus_failed = 0;
  for (int t = 0; t < trials; ++t) {
    const double truth = 60 * unit(rng);
    std::vector<Estimate> in, uniform;
    for (std::size_t m = 0; m < models.size(); ++m) {
      double err = models[m].sigma_deg * normal(rng);
      if (unit(rng) < models[m].outlier_rate) {
        err = (unit(rng) < 0.5 ? -1 : 1) * (0.3 + 0.9 * unit(rng));
      }
      const double reported = models[m].sigma_deg * std::exp(0.4 * normal(rng));
      in.push_back(Vote(models[m].id, truth + err, reported));
      uniform.push_back(Vote(models[m].id, truth + err, 0.05));
      single_sum[m] += std::abs(err);
    }
    const FusionResult mdv = MultiDescriptorVote(in, {});
    const FusionResult plus = Plus(in);
    const FusionResult plus_uniform = Plus(uniform);
    // A failure counts as a 1 deg miss, so failing is never cheaper than a bad answer.
    mdv_failed += !mdv.estimate.ok;
    plus_failed += !plus.estimate.ok;
    mdv_sum += mdv.estimate.ok ? std::abs(mdv.estimate.rotation_deg - truth) : 1.0;
    plus_sum += plus.estimate.ok ? std::abs(plus.estimate.rotation_deg - truth) : 1.0;
    plus_uniform_sum += plus_uniform.estimate.ok ? std::abs(plus_uniform.estimate.rotation_deg - truth) : 1.0;
  }
  const double mdv_mean = mdv_sum / trials, plus_mean = plus_sum / trials;
  const double best_single = *std::min_element(single_sum.begin(), single_sum.end()) / trials;
  std::printf(
      "simulated votes, %d trials: mean abs error MDv %.4f (%d failed), MDv+ %.4f (%d "
      "failed), MDv+ with equal sigmas %.4f, best single measure %.4f deg\n",
      trials, mdv_mean, mdv_failed, plus_mean, plus_failed, plus_uniform_sum / trials, best_single);
  EXPECT_LT(plus_mean, 0.85 * mdv_mean);    // measured 0.0185 vs 0.0243
  EXPECT_LT(plus_mean, 0.5 * best_single);  // 0.0185 vs 0.057
  EXPECT_EQ(plus_failed, 0);
  // The weights, not only the mode seeking, bring the gain (equal sigmas: 0.0273).
  EXPECT_LT(plus_mean, 0.85 * plus_uniform_sum / trials);
}

// ---------------------------------------------------------------------------------------------
// MDv+ refinement on a real frame.

// The milk frame as model, its synthesised B rotated by 20 deg as sample. Loaded once, inside
// the first test that needs it, so that missing data fails that test (an exception in a test body
// is a failure; in SetUpTestSuite gtest would only skip the tests).
constexpr double kMilkTruthDeg = 20.0;
struct MilkPair {
  Frame model, sample;
};
const MilkPair& Milk() {
  static const MilkPair pair = [] {
    MilkPair p;
    p.model = LoadPcd(test::MilkPcd());
    KinectNoiseOptions noise;
    noise.random_seed = 3;
    p.sample = RotateFrame(SynthesizeKinectB(p.model, noise), kMilkTruthDeg);
    return p;
  }();
  return pair;
}

class MdvPlusMilk : public ::testing::Test {
 protected:
  // Votes 0.1-0.3 deg off the truth; the most precise 3D vote carries Rz(20.2).
  static std::vector<Estimate> Votes() {
    return {Vote(kSift, 20.1, 0.04), Vote(kSurf, 19.85, 0.05),   Vote(kOrb, 20.3, 0.1),
            Vote(kFpfh, 20.2, 0.08), Vote(kShot352, 19.75, 0.2), Vote(kMd3dR, 20.25, 0.15)};
  }
  static constexpr double kTruthDeg = kMilkTruthDeg;
};

TEST_F(MdvPlusMilk, IcpRefinesTheFusedMotion) {
  const FusionResult r = MdvPlus(Votes(), Milk().model, Milk().sample, MdvPlusOptions{});
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  const Json& ref = r.estimate.details["refinement"];
  ASSERT_EQ(ref["status"], "accepted") << ref.dump(1);
  EXPECT_EQ(ref["initial"], "3D vote FPFH");
  EXPECT_EQ(r.estimate.details["source"], "icp");
  // The proxy's RANSAC + point-to-plane ICP: max 0.019 deg over 130 noisy samples.
  EXPECT_NEAR(r.estimate.rotation_deg, kTruthDeg, 0.02) << ref.dump(1);
  EXPECT_NEAR(AngleFromRigidDeg(r.estimate.T_sample_from_a), r.estimate.rotation_deg, 1e-12);
  // Most of the milk frame stays in view after 20 deg (corners rotate out); noise ~2 mm at 1 m.
  EXPECT_GT(ref["fitness"].get<double>(), 0.5);
  EXPECT_LT(ref["rmse_m"].get<double>(), 0.01);
  EXPECT_DOUBLE_EQ(r.estimate.residual_rms, ref["rmse_m"].get<double>());
  const double fused = r.estimate.details["fused_deg"].get<double>();
  std::printf(
      "milk 20 deg: fused %.4f, ICP %.4f (error %.4f deg), fitness %.3f, rmse %.4f m, "
      "%.2f s\n",
      fused, r.estimate.rotation_deg, r.estimate.rotation_deg - kTruthDeg, ref["fitness"].get<double>(),
      ref["rmse_m"].get<double>(), ref["seconds"].get<double>());
  EXPECT_GT(std::abs(fused - kTruthDeg), std::abs(r.estimate.rotation_deg - kTruthDeg));
}

TEST_F(MdvPlusMilk, StartsFromTheFusedAngleWithoutA3dVote) {
  // Every 3D measure failed (say, its features did): the 2D mode has no 3D vote to start from.
  const std::vector<Estimate> in = {Vote(kSift, 20.1, 0.04), Vote(kSurf, 19.85, 0.05), Vote(kOrb, 20.3, 0.1),
                                    Failed(kFpfh), Failed(kMd3dR)};
  const FusionResult r = MdvPlus(in, Milk().model, Milk().sample, MdvPlusOptions{});
  ASSERT_TRUE(r.estimate.ok) << r.estimate.reason;
  const Json& ref = r.estimate.details["refinement"];
  EXPECT_EQ(ref["initial"], "Rz(fused)");
  ASSERT_EQ(ref["status"], "accepted") << ref.dump(1);
  EXPECT_NEAR(r.estimate.rotation_deg, kTruthDeg, 0.02) << ref.dump(1);
}

TEST_F(MdvPlusMilk, FallsBackToTheFusedAngleWhenIcpIsNotTrusted) {
  // A sanity bound below the refinement's real move: rejected, the fused angle is kept.
  MdvPlusOptions tight;
  tight.max_refinement_shift_deg = 0.001;
  const FusionResult r = MdvPlus(Votes(), Milk().model, Milk().sample, tight);
  ASSERT_TRUE(r.estimate.ok);
  const Json& ref = r.estimate.details["refinement"];
  EXPECT_EQ(ref["status"], "rejected");
  EXPECT_NE(ref["reason"].get<std::string>().find("moved"), std::string::npos);
  EXPECT_EQ(r.estimate.details["source"], "fused");
  EXPECT_DOUBLE_EQ(r.estimate.rotation_deg, r.estimate.details["fused_deg"].get<double>());
  // ICP that cannot run (no clouds) fails and falls back as well, never throws.
  const FusionResult none = MdvPlus(Votes(), Frame{}, Frame{}, MdvPlusOptions{});
  ASSERT_TRUE(none.estimate.ok);
  EXPECT_EQ(none.estimate.details["refinement"]["status"], "failed");
  EXPECT_EQ(none.estimate.rotation_deg, r.estimate.rotation_deg);
}

}  // namespace
}  // namespace mdreg::eval
