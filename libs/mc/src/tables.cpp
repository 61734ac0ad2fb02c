#include "slamcast/mc/tables.h"

namespace slamcast::mc {
namespace {

// The six faces as corner cycles; kFaceEdges[f][k] joins kFaceCorners[f][k] and [k + 1].
constexpr int kFaceCorners[6][4] = {{0, 1, 2, 3}, {4, 5, 6, 7}, {0, 1, 5, 4}, {3, 2, 6, 7}, {0, 3, 7, 4}, {1, 2, 6, 5}};

constexpr int edge_between(int a, int b) {
  for (int e = 0; e < 12; ++e) {
    if ((kEdgeCorners[e][0] == a && kEdgeCorners[e][1] == b) || (kEdgeCorners[e][0] == b && kEdgeCorners[e][1] == a)) {
      return e;
    }
  }
  return -1;
}

constexpr bool share_face(int e1, int e2) {
  for (const auto& face : kFaceCorners) {
    int found = 0;
    for (int k = 0; k < 4; ++k) {
      const int e = edge_between(face[k], face[(k + 1) % 4]);
      found += (e == e1 || e == e2) ? 1 : 0;
    }
    if (found == 2) return true;
  }
  return false;
}

// Edge midpoint in half-voxel units (integers, so the derivation stays exact).
constexpr std::array<int, 3> midpoint2(int e) {
  const int a = kEdgeCorners[e][0];
  const int b = kEdgeCorners[e][1];
  return {kCornerOffset[a][0] + kCornerOffset[b][0], kCornerOffset[a][1] + kCornerOffset[b][1],
          kCornerOffset[a][2] + kCornerOffset[b][2]};
}

constexpr CaseTriangles derive_case(int mc_case) {
  auto inside = [mc_case](int corner) { return ((mc_case >> corner) & 1) != 0; };

  // Each cut edge lies on two faces and gets one segment partner on each.
  int partner[12][2] = {};
  int partners[12] = {};
  auto link = [&](int a, int b) {
    partner[a][partners[a]++] = b;
    partner[b][partners[b]++] = a;
  };
  for (const auto& face : kFaceCorners) {
    int cut[4] = {};
    int cuts = 0;
    for (int k = 0; k < 4; ++k) {
      if (inside(face[k]) != inside(face[(k + 1) % 4])) cut[cuts++] = k;
    }
    if (cuts == 2) {
      link(edge_between(face[cut[0]], face[(cut[0] + 1) % 4]), edge_between(face[cut[1]], face[(cut[1] + 1) % 4]));
    } else if (cuts == 4) {
      // Ambiguous face: a segment around each inside corner keeps them apart.
      for (int k = 0; k < 4; ++k) {
        if (!inside(face[k])) continue;
        link(edge_between(face[(k + 3) % 4], face[k]), edge_between(face[k], face[(k + 1) % 4]));
      }
    }
  }

  CaseTriangles out;
  bool visited[12] = {};
  for (int start = 0; start < 12; ++start) {
    if (partners[start] == 0 || visited[start]) continue;
    int loop[12] = {};
    int n = 0;
    int previous = -1;
    int current = start;
    while (!visited[current]) {
      visited[current] = true;
      loop[n++] = current;
      const int next = partner[current][0] != previous ? partner[current][0] : partner[current][1];
      previous = current;
      current = next;
    }
    // Newell normal of the polygon against the inside-to-outside direction of its edges.
    long normal[3] = {};
    long outward[3] = {};
    for (int i = 0; i < n; ++i) {
      const auto p = midpoint2(loop[i]);
      const auto q = midpoint2(loop[(i + 1) % n]);
      normal[0] += static_cast<long>(p[1] - q[1]) * (p[2] + q[2]);
      normal[1] += static_cast<long>(p[2] - q[2]) * (p[0] + q[0]);
      normal[2] += static_cast<long>(p[0] - q[0]) * (p[1] + q[1]);
      const int a = kEdgeCorners[loop[i]][0];
      const int b = kEdgeCorners[loop[i]][1];
      const int from = inside(a) ? a : b;
      const int to = inside(a) ? b : a;
      for (int d = 0; d < 3; ++d) outward[d] += kCornerOffset[to][d] - kCornerOffset[from][d];
    }
    const bool reverse = normal[0] * outward[0] + normal[1] * outward[1] + normal[2] * outward[2] < 0;
    // Fan from the first apex whose diagonals avoid joining two edges of one face: such a
    // diagonal lies in the face, where the neighbouring cube may draw it too, and the edge
    // would be shared by four triangles.
    int apex = -1;
    for (int a = 0; a < n && apex < 0; ++a) {
      bool ok = true;
      for (int k = 2; k + 1 < n && ok; ++k) ok = !share_face(loop[a], loop[(a + k) % n]);
      if (ok) apex = a;
    }
    if (apex < 0) throw "no fan of the polygon avoids in-face diagonals";
    auto vertex = [&](int i) {
      const int j = (apex + i) % n;
      return reverse ? loop[(2 * apex - j + n) % n] : loop[j];
    };
    for (int i = 1; i + 1 < n; ++i) {
      if (out.count >= kMaxCaseTriangles) throw "more triangles than kMaxCaseTriangles";
      out.edges[3 * out.count + 0] = static_cast<uint8_t>(vertex(0));
      out.edges[3 * out.count + 1] = static_cast<uint8_t>(vertex(i));
      out.edges[3 * out.count + 2] = static_cast<uint8_t>(vertex(i + 1));
      ++out.count;
    }
  }
  return out;
}

constexpr McTables derive_tables() {
  McTables t;
  for (int c = 0; c < 256; ++c) {
    uint16_t cut = 0;
    for (int e = 0; e < 12; ++e) {
      if (((c >> kEdgeCorners[e][0]) & 1) != ((c >> kEdgeCorners[e][1]) & 1)) cut |= uint16_t(1u << e);
    }
    t.cut_edges[c] = cut;
    t.triangles[c] = derive_case(c);
  }
  return t;
}

constexpr McTables kTables = derive_tables();

// Spot checks against the classic table: one corner gives one triangle, a face of four
// corners a quad, the complement of a single corner one triangle.
static_assert(kTables.triangles[0].count == 0 && kTables.triangles[255].count == 0);
static_assert(kTables.triangles[1].count == 1 && kTables.triangles[0x0f].count == 2);
static_assert(kTables.triangles[0xfe].count == 1 && kTables.cut_edges[1] == 0x109);

}  // namespace

const McTables& mc_tables() { return kTables; }

}  // namespace slamcast::mc
