#pragma once
// Central differences for gradient checks: (f(x + h) - f(x - h)) / 2h, with x restored.

namespace mas::test {

template <class F>
double central_difference(double& x, double h, F&& f) {
  const double keep = x;
  x = keep + h;
  const double up = f();
  x = keep - h;
  const double down = f();
  x = keep;
  return (up - down) / (2 * h);
}

}  // namespace mas::test
