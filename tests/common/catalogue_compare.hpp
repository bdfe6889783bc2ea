// Two catalogues hold the same data: every scene (frames to the byte, ground truth, metadata) and
// every sample (frame, mask, transforms, pose, overlap, provenance), and the same root
// attributes but the time of the last edit. Through the C++ reader, so that what mdreg-eval reads
// is what is compared; the pytest twin walks every HDF5 object with h5py.
#pragma once
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "mdreg/catalogue.hpp"

namespace mdreg::test {

// Bytes, so that NaN equals NaN where both hold it.
template <class T>
bool SameBytes(const T& a, const T& b) {
  return std::memcmp(&a, &b, sizeof(T)) == 0;
}

inline void ExpectSameFrame(const Frame& a, const Frame& b, const std::string& what) {
  EXPECT_EQ(a.width, b.width) << what;
  EXPECT_EQ(a.height, b.height) << what;
  EXPECT_TRUE(SameBytes(a.intrinsics, b.intrinsics)) << what;
  EXPECT_TRUE(a.rgb == b.rgb) << what << ": rgb differs";
  EXPECT_TRUE(a.xyz.size() == b.xyz.size() &&
              std::memcmp(a.xyz.data(), b.xyz.data(), a.xyz.size() * sizeof(float)) == 0)
      << what << ": xyz differs";
}

inline void ExpectSameCatalogue(const std::string& path_a, const std::string& path_b) {
  const Catalogue a = Catalogue::Open(path_a), b = Catalogue::Open(path_b);
  Json attrs_a = a.attributes(), attrs_b = b.attributes();
  attrs_a.erase("modified_utc");
  attrs_b.erase("modified_utc");
  EXPECT_EQ(attrs_a, attrs_b);
  ASSERT_EQ(a.Scenes(), b.Scenes());
  EXPECT_EQ(a.StoredFrames(), b.StoredFrames());
  for (const std::string& name : a.Scenes()) {
    const SceneRecord x = a.LoadScene(name), y = b.LoadScene(name);
    ExpectSameFrame(x.a, y.a, "scene " + name + " A");
    ExpectSameFrame(x.b, y.b, "scene " + name + " B");
    EXPECT_EQ(x.b_origin, y.b_origin) << name;
    EXPECT_EQ(x.gt, y.gt) << name;
    EXPECT_EQ(x.is_static, y.is_static) << name;
    EXPECT_TRUE(SameBytes(x.T_b_from_a, y.T_b_from_a)) << name;
    EXPECT_EQ(x.meta, y.meta) << name;
  }
  const std::vector<SampleInfo> sa = a.Samples(), sb = b.Samples();
  ASSERT_EQ(sa.size(), sb.size());
  for (std::size_t i = 0; i < sa.size(); ++i) {
    ASSERT_EQ(sa[i].Id(), sb[i].Id());
    const SampleRecord x = a.LoadSample(sa[i].Id()), y = b.LoadSample(sb[i].Id());
    const std::string id = x.Id();
    EXPECT_EQ(x.kind, y.kind) << id;
    EXPECT_EQ(x.gt, y.gt) << id;
    EXPECT_TRUE(SameBytes(x.rotation_deg, y.rotation_deg)) << id;
    EXPECT_TRUE(SameBytes(x.reference_angle_deg, y.reference_angle_deg)) << id;
    EXPECT_TRUE(SameBytes(x.overlap, y.overlap)) << id;
    EXPECT_TRUE(SameBytes(x.pose, y.pose)) << id;
    EXPECT_TRUE(SameBytes(x.pivot_z_m, y.pivot_z_m)) << id;
    EXPECT_EQ(x.view_meta, y.view_meta) << id;
    ExpectSameFrame(x.frame, y.frame, "sample " + id);
    EXPECT_TRUE(x.image_mask == y.image_mask) << id;
    EXPECT_TRUE(SameBytes(x.H_sample_from_a, y.H_sample_from_a)) << id;
    EXPECT_TRUE(SameBytes(x.T_sample_from_a, y.T_sample_from_a)) << id;
  }
}

}  // namespace mdreg::test
