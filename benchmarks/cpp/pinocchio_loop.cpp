// The closed loop of ladrc.simulation.simulate_reference in C++ on Pinocchio: the "C++ Pinocchio loop"
// the compiled engine is compared with (benchmarks/bench_engines.py --cpp builds and runs it).
//
// Same algorithm as the Python loop: per sample, the controller (discrete current-form LESO +
// LADRC law, or PID) on the exact angles, the plant's acceleration at the sample (pinocchio::aba,
// viscous friction on the link side), logging into preallocated arrays, then one RK4 step per
// sample reusing that acceleration as the first stage. Rigid joints, ideal sensor, no disturbance,
// sine reference: what paper-tracking needs.
//
// Input (a text file written by bench_engines.py): whitespace-separated numbers, in the order read
// below; the chain is given as Pinocchio's own model of the URDF (joint type and axis, placement,
// inertia per joint), so no URDF parser is needed here. Output: per controller the median and min loop time of `repeat` runs and
// the final q, so that the results can be checked against the other engines.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "pinocchio/multibody.hpp"
#include "pinocchio/algorithm/aba.hpp"

using Vec = Eigen::VectorXd;

struct Ctrl {
  int kind;  // 0 LADRC, 1 PID
  bool ff;
  Vec L1, L2, L3, kp, kd, b0, g1, g2, ki;
};

int main(int argc, char** argv) {
  if (argc < 2) { std::cerr << "usage: pinocchio_loop PARAMS\n"; return 2; }
  std::ifstream in(argv[1]);
  int n, steps, repeat, nctrl;
  double h;
  in >> n >> steps >> h >> repeat >> nctrl;
  auto readv = [&](Vec& v) { v.resize(n); for (int j = 0; j < n; ++j) in >> v[j]; };
  pinocchio::Model model;
  for (int j = 0; j < n; ++j) {  // type (0 RX, 1 RY, 2 RZ, 3 unaligned), axis (3), R (9, row-major), p (3), m, c (3), I (9)
    int type;
    double ax[3], R[9], p[3], m, c[3], I[9];
    in >> type;
    for (double& x : ax) in >> x;
    for (double& x : R) in >> x;
    for (double& x : p) in >> x;
    in >> m;
    for (double& x : c) in >> x;
    for (double& x : I) in >> x;
    Eigen::Matrix3d Rm;
    Rm << R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8];
    Eigen::Matrix3d Im;
    Im << I[0], I[1], I[2], I[3], I[4], I[5], I[6], I[7], I[8];
    pinocchio::SE3 M(Rm, Eigen::Vector3d(p[0], p[1], p[2]));
    const std::string name = "j" + std::to_string(j + 1);
    pinocchio::JointIndex id;
    if (type == 0) id = model.addJoint(j, pinocchio::JointModelRX(), M, name);
    else if (type == 1) id = model.addJoint(j, pinocchio::JointModelRY(), M, name);
    else if (type == 2) id = model.addJoint(j, pinocchio::JointModelRZ(), M, name);
    else id = model.addJoint(j, pinocchio::JointModelRevoluteUnaligned(ax[0], ax[1], ax[2]), M, name);
    model.appendBodyToJoint(id, pinocchio::Inertia(m, Eigen::Vector3d(c[0], c[1], c[2]), Im));
  }
  Vec armature, viscous, q0, v0, off, amp, om, ph;
  readv(armature); readv(viscous); readv(q0); readv(v0); readv(off); readv(amp); readv(om); readv(ph);
  std::vector<Ctrl> ctrls(nctrl);
  for (auto& c : ctrls) {
    int ff;
    in >> c.kind >> ff;
    c.ff = ff != 0;
    readv(c.L1); readv(c.L2); readv(c.L3); readv(c.kp); readv(c.kd); readv(c.b0); readv(c.g1); readv(c.g2);
    readv(c.ki);
  }
  model.armature = armature;
  model.gravity.linear(Eigen::Vector3d(0, 0, -9.81));
  pinocchio::Data data(model);
  const int rows = steps + 1;
  std::vector<double> logq(rows * n), logv(rows * n), logtau(rows * n), logz(rows * 3 * n);
  for (int ci = 0; ci < nctrl; ++ci) {
    const Ctrl& c = ctrls[ci];
    std::vector<double> times;
    Vec q, v;
    for (int r = 0; r <= repeat; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      q = q0; v = v0;
      Vec z0 = q0, z1 = v0, z2 = Vec::Zero(n), uprev = Vec::Zero(n), integ = Vec::Zero(n), prev = Vec::Zero(n);
      Vec tau(n), a(n), tin(n), q2(n), v2(n), q3(n), v3(n), q4(n), v4(n), k2(n), k3(n), k4(n);
      Vec qr(n), vr(n), ar(n);
      bool started = false;
      const double hh = 0.5 * h * h, ch = 0.5 * h, c6 = h / 6.0;
      for (int k = 0; k < rows; ++k) {
        const double t = k * h;
        for (int j = 0; j < n; ++j) {
          const double arg = om[j] * t + ph[j], s = std::sin(arg), co = std::cos(arg);
          qr[j] = off[j] + amp[j] * s; vr[j] = amp[j] * om[j] * co; ar[j] = -amp[j] * om[j] * om[j] * s;
        }
        for (int j = 0; j < n; ++j) {  // controller on the exact angle
          if (c.kind == 0) {
            if (started) {
              const double a0 = z0[j], a1 = z1[j], a2 = z2[j];
              z0[j] = ((a0 + h * a1) + hh * a2) + c.g1[j] * uprev[j];
              z1[j] = (a1 + h * a2) + c.g2[j] * uprev[j];
            }
            const double e = q[j] - z0[j];
            z0[j] += c.L1[j] * e; z1[j] += c.L2[j] * e; z2[j] += c.L3[j] * e;
            double u0 = c.kp[j] * (qr[j] - z0[j]) - c.kd[j] * z1[j];
            if (c.ff) { u0 += c.kd[j] * vr[j]; u0 += ar[j]; }
            tau[j] = (u0 - z2[j]) / c.b0[j];
            uprev[j] = tau[j];
          } else {
            const double e = qr[j] - q[j];
            const double d = started ? (e - prev[j]) / h : vr[j] - v0[j];
            prev[j] = e;
            integ[j] += h * e;
            tau[j] = (c.kp[j] * e + c.ki[j] * integ[j]) + c.kd[j] * d;
          }
        }
        started = true;
        tin = tau - viscous.cwiseProduct(v);
        a = pinocchio::aba(model, data, q, v, tin);
        for (int j = 0; j < n; ++j) {
          logq[k * n + j] = q[j]; logv[k * n + j] = v[j]; logtau[k * n + j] = tau[j];
          logz[(k * 3) * n + j] = z0[j]; logz[(k * 3 + 1) * n + j] = z1[j]; logz[(k * 3 + 2) * n + j] = z2[j];
        }
        if (k == steps) break;
        q2 = q + ch * v; v2 = v + ch * a;
        tin = tau - viscous.cwiseProduct(v2); k2 = pinocchio::aba(model, data, q2, v2, tin);
        q3 = q + ch * v2; v3 = v + ch * k2;
        tin = tau - viscous.cwiseProduct(v3); k3 = pinocchio::aba(model, data, q3, v3, tin);
        q4 = q + h * v3; v4 = v + h * k3;
        tin = tau - viscous.cwiseProduct(v4); k4 = pinocchio::aba(model, data, q4, v4, tin);
        q = q + c6 * (((v + 2.0 * v2) + 2.0 * v3) + v4);
        v = v + c6 * (((a + 2.0 * k2) + 2.0 * k3) + k4);
      }
      auto t1 = std::chrono::steady_clock::now();
      if (r > 0) times.push_back(std::chrono::duration<double>(t1 - t0).count());  // r == 0: warm-up
    }
    std::sort(times.begin(), times.end());
    std::cout.precision(17);
    std::cout << "controller " << ci << " median " << times[times.size() / 2] << " min " << times.front() << " q";
    for (int j = 0; j < n; ++j) std::cout << ' ' << q[j];
    std::cout << '\n';
  }
  return 0;
}
