<?xml version="1.0" encoding="utf-8"?>
<annotations>
  <version>1.1</version>
  <meta><task><name>drogue frames</name><size>1</size></task></meta>
  <image id="0" name="frame_0001.png" width="1280" height="960">
    <ellipse label="hub" source="manual" occluded="0" cx="713.999" cy="315.782" rx="32.739" ry="32.426" rotation="317.626" z_order="0">
    </ellipse>
    <polygon label="rim" source="manual" occluded="0" points="775.987,248.588;788.848,266.794;796.521,287.754;798.483,310.039;794.6,332.129;785.138,352.521;770.741,369.824;752.39,382.859;731.335,390.737;709.013,392.922;686.943,389.265;666.63,380.016;649.458,365.803;636.597,347.597;628.925,326.637;626.963,304.352;630.845,282.261;640.307,261.87;654.704,244.567;673.055,231.532;694.11,223.654;716.432,221.469;738.502,225.125;758.815,234.375" z_order="0">
    </polygon>
  </image>
</annotations>
